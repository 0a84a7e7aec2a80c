"""Config is data, validated once (DESIGN.md).

A config file is TOML. Its schema is the tree of parameter dataclasses that the packages
declare with `hal.params.param` (unit, default, range); nothing here knows what a key means.
An unknown key, a wrong type or an out-of-range value stops start-up with a ConfigError that
names the key, the value and what is allowed. `--set section.key=value` overrides go through
the same checks.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import typing
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A config problem, phrased for a one-line message to the user."""


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_section(f: dataclasses.Field) -> bool:
    return bool(f.metadata.get("section"))


# Units that say "no unit": "-" (a count, a flag, a name) and "1" (a ratio), shown blank.
DIMENSIONLESS = ("-", "1", "")


def unit_of(f: dataclasses.Field) -> str | None:
    """The key's unit as shown to a user: None for a dimensionless key."""
    unit = f.metadata.get("unit", "")
    return None if unit in DIMENSIONLESS else unit


def _allowed(f: dataclasses.Field, typ: Any) -> str:
    m = f.metadata
    if m.get("choices"):
        return "one of " + ", ".join(repr(c) for c in m["choices"])
    lo, hi, unit = m.get("lo"), m.get("hi"), unit_of(f)
    rng = f"{typ.__name__}"
    if lo is not None or hi is not None:
        rng += f" in [{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
    return rng + (f" {unit}" if unit else "")


def _coerce(key: str, value: Any, f: dataclasses.Field, typ: Any) -> Any:
    """Check one scalar against its field's type, range and choices."""
    bad = f"{key} = {_short(value)} is not allowed (expected {_allowed(f, typ)})"
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(bad)
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(bad)
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(bad)
        if isinstance(value, int) and abs(value) > 1e300:
            raise ConfigError(bad)  # float() of a huge int overflows, or loses its meaning
        value = float(value)
        if not math.isfinite(value):  # NaN, or 1e999 read as inf: never a setting
            raise ConfigError(f"{key} = {value!r} is not a finite number ({_allowed(f, typ)})")
    elif typ is str:
        if not isinstance(value, str):
            raise ConfigError(bad)
        choices = f.metadata.get("choices")
        if choices and value not in choices:
            raise ConfigError(bad)
        return value
    else:
        raise ConfigError(f"{key}: unsupported parameter type {typ!r}")
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(bad)
    return value


def _unknown(key: str, prefix: str, fields: dict[str, dataclasses.Field]) -> str:
    """'unknown key run.rte_hz (did you mean rate_hz?)', or the table's known keys."""
    near = difflib.get_close_matches(key, list(fields), n=1, cutoff=0.6)
    if near:
        return f"unknown key {prefix}{key} (did you mean {near[0]}?)"
    return f"unknown key {prefix}{key} (known in this table: {', '.join(sorted(fields))})"


def _build(cls: type, data: Any, prefix: str, errors: list[str]) -> Any:
    """build(), collecting every problem in errors (None when there was one here)."""
    where = prefix.rstrip(".") or "config"
    if not isinstance(data, dict):
        errors.append(f"{where} must be a table, got {_short(data)}")
        return None
    fields = {f.name: f for f in dataclasses.fields(cls)}
    types = _field_types(cls)
    n0 = len(errors)
    for k in data:
        if k not in fields:
            errors.append(_unknown(k, prefix, fields))
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            continue
        key = prefix + name
        try:
            if _is_section(f):
                kwargs[name] = _build(types[name], data[name], key + ".", errors)
            else:
                kwargs[name] = _coerce(key, data[name], f, types[name])
        except ConfigError as e:
            errors.append(str(e))
    if len(errors) > n0:
        return None
    try:
        return cls(**kwargs)
    except ValueError as e:  # a table's own cross-key check (e.g. b_min <= b_max)
        errors.append(f"{where}: {e}")
        return None


def build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Instantiate the parameter dataclass `cls` from a (possibly partial) TOML table.

    Every problem is reported, not only the first: one ConfigError, one line, the problems
    separated by '; ', each unknown key with a "did you mean" for a near miss."""
    errors: list[str] = []
    obj = _build(cls, data, prefix, errors)
    if errors:
        head = f"{len(errors)} problems: " if len(errors) > 1 else ""
        raise ConfigError(head + "; ".join(errors))
    return obj


def _short(value: Any, limit: int = 60) -> str:
    """repr() cut to a readable length (a value can be a whole table or a long string)."""
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def parse_override(text: str) -> tuple[list[str], Any]:
    """'sim.swimmer.speed_gain=0.6' -> (['sim', 'swimmer', 'speed_gain'], 0.6)."""
    if "\n" in text or "\r" in text or "\0" in text:
        # tomllib would read a second line as another key and drop it without a word
        raise ConfigError(f"--set {_short(text)}: a value may not hold a newline or NUL")
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, raw = text.split("=", 1)
    parts = [p for p in key.strip().split(".")]
    if not all(parts):
        raise ConfigError(f"--set {text!r}: empty key part")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is a string
    return parts, value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    for text in overrides:
        parts, value = parse_override(text)
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {text!r}: {p} is not a table")
        node[parts[-1]] = value
    return data


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict; every way it can be unreadable is one ConfigError line."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"config {p} is a directory, not a TOML file")
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"config {p} cannot be read: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise ConfigError(
            f"config {p} is not UTF-8 text (byte 0x{raw[e.start]:02x} on line {line}); "
            "save it as UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML ({e})") from None


def load(cls: type, path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Any:
    """Read, override and validate a TOML config file into the dataclass tree `cls`."""
    data = read_toml(path)
    apply_overrides(data, list(overrides))
    return build(cls, data)


def to_dict(obj: Any) -> dict[str, Any]:
    """A parameter tree as plain nested dicts (for the resolved config.toml)."""
    return dataclasses.asdict(obj)


def dump_toml(obj: Any) -> str:
    """The resolved config as TOML, with each key's unit as a comment."""
    lines: list[str] = []

    def emit(node: Any, prefix: str) -> None:
        scalars, sections = [], []
        for f in dataclasses.fields(node):
            (sections if _is_section(f) else scalars).append(f)
        if prefix and scalars:
            lines.append(f"\n[{prefix}]")
        for f in scalars:
            v = getattr(node, f.name)
            unit = unit_of(f)
            lines.append(f"{f.name} = {_toml_value(v)}" + (f"  # {unit}" if unit else ""))
        for f in sections:
            emit(getattr(node, f.name), f"{prefix}.{f.name}" if prefix else f.name)

    emit(obj, "")
    return "\n".join(lines).lstrip("\n") + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    return str(v)


def describe(cls: type, prefix: str = "") -> list[str]:
    """One line per key: name, default, unit, range, doc (for `firmware_host params`)."""
    out = []
    types = _field_types(cls)
    for f in dataclasses.fields(cls):
        key = prefix + f.name
        if _is_section(f):
            out += describe(types[f.name], key + ".")
            continue
        default = f.default
        out.append(
            f"{key} = {_toml_value(default)}  ({_allowed(f, types[f.name])})  "
            f"{f.metadata.get('doc', '')}".rstrip()
        )
    return out


def describe_json(cls: type, values: Any = None, prefix: str = "") -> list[dict[str, Any]]:
    """Every key as a dict for other tools (`firmware_host params --json`; the console and
    other tools build forms from it): key, section, type (bool, int, float, str), unit (None
    when dimensionless), default, min, max (None: unbounded), choices (None: any), doc, and
    with `values` (a validated config) the key's value there."""
    out: list[dict[str, Any]] = []
    types = _field_types(cls)
    for f in dataclasses.fields(cls):
        key = prefix + f.name
        if _is_section(f):
            sub = getattr(values, f.name) if values is not None else None
            out += describe_json(types[f.name], sub, key + ".")
            continue
        m = f.metadata
        item: dict[str, Any] = {
            "key": key,
            "section": prefix.rstrip("."),
            "type": types[f.name].__name__,
            "unit": unit_of(f),
            "default": f.default,
            "min": m.get("lo"),
            "max": m.get("hi"),
            "choices": list(m["choices"]) if m.get("choices") else None,
            "doc": m.get("doc", ""),
        }
        if values is not None:
            item["value"] = getattr(values, f.name)
        out.append(item)
    return out
