"""DESIGN.md's import rules, checked from the code's own import statements."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STDLIB = set(sys.stdlib_module_names)
PROJECT = {"hal", "sim_hal", "tracker", "servo", "firmware_host", "tools"}
DRIVERS = {"nidaqmx", "vmbpy", "usb", "serial"}

# package -> third-party and project top-level modules it may import
ALLOWED = {
    "hal": {"hal", "numpy"},
    "sim_hal": {"sim_hal", "hal", "numpy", "cv2"},
    "tracker": {"tracker", "hal", "numpy", "cv2", "filterpy"},
    # svgelements: servo.svg_drawing reads path files drawn in SVG (pure Python, no deps)
    "servo": {"servo", "hal", "numpy", "svgelements"},
}


def imports(path: Path, root: Path = ROOT) -> list[tuple[str, bool]]:
    """(module, at_top_level) for every import in a file; relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = ".".join(path.relative_to(root).with_suffix("").parts[:-1])
    top = {id(n) for n in tree.body}
    for n in tree.body:  # `if TYPE_CHECKING:` / try blocks at module level count as top level
        if isinstance(n, ast.If | ast.Try):
            top |= {id(c) for c in ast.walk(n)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, id(node) in top) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((mod, id(node) in top))
    return out


def files(package: str, root: Path = ROOT) -> list[Path]:
    return sorted((root / package).rglob("*.py"))


def violations(package: str, root: Path = ROOT) -> list[str]:
    bad = []
    for f in files(package, root):
        rel = f.relative_to(root)
        backend = rel.parts[2].removesuffix(".py") if rel.parts[:2] == ("hal", "backends") else None
        for mod, _ in imports(f, root):
            top = mod.split(".")[0]
            if top in STDLIB or top == "__future__":
                continue
            if backend is not None:
                # a backend may use hal and its own driver, never another backend
                other = mod.startswith("hal.backends.") and mod.split(".")[2] != backend
                if other:
                    bad.append(f"{rel}: {mod} (a backend importing another backend)")
                continue
            if top not in ALLOWED[package]:
                bad.append(f"{rel}: {mod}")
            elif mod.startswith("hal.backends") and package != "hal":
                bad.append(f"{rel}: {mod} (pure code importing a backend)")
    return bad


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_what_design_allows(package):
    bad = violations(package)
    assert not bad, "imports against DESIGN.md:\n" + "\n".join(bad)


def test_hardware_drivers_are_imported_lazily_everywhere():
    bad = []
    for package in PROJECT:
        for f in files(package):
            for mod, at_top in imports(f):
                if mod.split(".")[0] in DRIVERS and at_top:
                    bad.append(f"{f.relative_to(ROOT)}: {mod} at module level")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_forbidden_imports(tmp_path):
    # The rule check itself must be able to fail.
    (tmp_path / "servo").mkdir()
    (tmp_path / "servo" / "probe.py").write_text("import firmware_host.loop\nfrom . import x\n")
    (tmp_path / "hal" / "backends").mkdir(parents=True)
    (tmp_path / "hal" / "backends" / "ni.py").write_text("from hal.backends.serial_amp import A\n")
    assert violations("servo", tmp_path) == ["servo/probe.py: firmware_host.loop"]
    assert violations("hal", tmp_path) == [
        "hal/backends/ni.py: hal.backends.serial_amp (a backend importing another backend)"
    ]
