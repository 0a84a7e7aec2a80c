"""`python -m firmware_host doctor --config FILE`: is everything this config needs here?

Checks, in plain words, what a run on the bench would trip over:
  config   the file against what `run` accepts, and each device table against its backend;
  drivers  each driver package (nidaqmx, vmbpy, pyserial, pyusb, OpenCV): installed, which
           version, and whether the configured bench needs it;
  devices  the chosen coil driver (NI-DAQmx runtime and the AO/AI channels; the serial port;
           the USBTMC instrument) without making any output live, and the chosen camera, opened
           as `run` opens it until its first frame arrives;
  protections  what zeroes the coils if the PC dies (issue 11): the NI AO idle 0 V and chassis
           watchdog (asked of the hardware), the amplifier's watchdog (from the config), and
           the generator's lack of any dead-man. A bench without one is a WARN line;
  usb      every USB device the machine sees (pyusb, else Linux's /sys), with a maker's name
           for the ones a bench has.

Config layout read here (firmware_host.bench_config.BenchConfig):
  [run] backend = "sim" | "bench";  [coil_driver] backend = "nidaq" | "serial_amp" |
  "generator" with the tables [nidaq], [serial_amp], [generator] + [usbtmc];  [camera]
  backend = "vimba" | "opencv" with [camera.vimba], [camera.opencv].
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_host import config
from hal.backends import nidaq
from hal.backends.nidaq import NiDaqParams
from hal.backends.opencv_camera import OpenCVCamera, OpenCVCameraParams
from hal.backends.scpi_generator import ScpiGeneratorParams
from hal.backends.serial_amp import SerialAmpParams
from hal.backends.usbtmc import UsbtmcParams
from hal.backends.vimba_camera import VimbaCamera, VimbaCameraParams

OK, MISSING, FAIL, WARN, INFO = "OK", "MISSING", "FAIL", "WARN", "INFO"
_PROBLEMS = (MISSING, FAIL)

# package -> (module, how to install, what it is for)
DRIVERS = {
    "nidaqmx": ("nidaqmx", "pip install nidaqmx", "NI CompactDAQ outputs"),
    "pyserial": ("serial", "pip install pyserial", "the serial amplifier"),
    "pyusb": ("usb", "pip install pyusb (and libusb)", "the USBTMC generator, the USB list"),
    "vmbpy": ("vmbpy", "pip install vmbpy (and Vimba X)", "the Allied Vision camera"),
    "opencv": ("cv2", "pip install opencv-python-headless", "UVC cameras and recordings"),
}
COIL_BACKENDS = ("nidaq", "serial_amp", "generator")
CAMERA_BACKENDS = ("vimba", "opencv")
NEEDS = {
    "nidaq": "nidaqmx",
    "serial_amp": "pyserial",
    "generator": "pyusb",
    "vimba": "vmbpy",
    "opencv": "opencv",
}
TABLES = {
    "nidaq": NiDaqParams,
    "serial_amp": SerialAmpParams,
    "generator": ScpiGeneratorParams,
    "usbtmc": UsbtmcParams,
}
CAMERA_TABLES = {"vimba": VimbaCameraParams, "opencv": OpenCVCameraParams}
# USB vendor ids a swimmer bench is likely to have
USB_VENDORS = {
    0x1AB2: "Allied Vision",
    0x3923: "National Instruments",
    0x0957: "Keysight (Agilent)",
    0x2A8D: "Keysight",
    0x1AB1: "Rigol",
    0xF4EC: "Siglent",
    0xF4ED: "Siglent",
    0x0699: "Tektronix",
    0x0403: "FTDI (USB-serial)",
    0x10C4: "Silicon Labs (USB-serial)",
    0x067B: "Prolific (USB-serial)",
    0x1A86: "WCH (USB-serial)",
    0x046D: "Logitech",
}
_USBTMC_CLASS, _USBTMC_SUBCLASS = 0xFE, 0x03


@dataclass(frozen=True)
class Check:
    area: str  # config, driver, coil driver, camera, usb
    name: str
    status: str  # OK, MISSING, FAIL, WARN, INFO
    detail: str


@dataclass
class DoctorReport:
    config_path: str
    summary: str = ""
    checks: list[Check] = field(default_factory=list)
    unreadable: bool = False  # no file, or not TOML: nothing else was checked

    def add(self, area: str, name: str, status: str, detail: str) -> None:
        self.checks.append(Check(area, name, status, detail))

    @property
    def problems(self) -> list[Check]:
        return [c for c in self.checks if c.status in _PROBLEMS]

    @property
    def ok(self) -> bool:
        return not self.problems

    def find(self, area: str, name: str | None = None) -> list[Check]:
        return [c for c in self.checks if c.area == area and (name is None or c.name == name)]

    def text(self) -> str:
        lines = [f"doctor: {self.config_path}" + (f" ({self.summary})" if self.summary else "")]
        for c in self.checks:
            lines.append(f"  {c.status:<8} {(c.area + ' ' + c.name).strip():<24} {c.detail}")
        n = len(self.problems)
        lines.append(
            "everything this config needs is here"
            if n == 0
            else f"{n} problem{'s' * (n != 1)}: see the MISSING and FAIL lines"
        )
        return "\n".join(lines)


def _try(fn: Callable[[], Any]) -> tuple[Any, Exception | None]:
    try:
        return fn(), None
    except Exception as e:  # the doctor reports everything, raises nothing
        return None, e


def _import(module: str) -> tuple[Any, Exception | None]:
    return _try(lambda: importlib.import_module(module))


# ---- config ---------------------------------------------------------------------------------
def _check_config(rep: DoctorReport, path: Path, data: dict[str, Any]) -> None:
    from firmware_host.bench_config import BenchConfig

    _, e = _try(lambda: config.load(BenchConfig, path))
    if e is None:
        rep.add("config", "", OK, "the whole file is valid for `run`")
    else:
        rep.add("config", "", FAIL, f"`run` would refuse it: {e}")
    for name, cls in TABLES.items():
        if name in data:
            _, e = _try(lambda n=name, c=cls: config.build(c, data[n], n + "."))
            rep.add("config", f"[{name}]", OK if e is None else FAIL, str(e) if e else "valid")
    cam = data.get("camera", {})
    for name, cls in CAMERA_TABLES.items():
        if name in cam:
            key = f"camera.{name}"
            _, e = _try(lambda n=name, c=cls, k=key: config.build(c, cam[n], k + "."))
            rep.add("config", f"[{key}]", OK if e is None else FAIL, str(e) if e else "valid")


# ---- drivers --------------------------------------------------------------------------------
def _check_drivers(rep: DoctorReport, needed: set[str]) -> dict[str, Any]:
    mods = {}
    for pkg, (module, install, what) in DRIVERS.items():
        m, e = _import(module)
        if e is None:
            mods[pkg] = m
            ver = getattr(m, "__version__", "") or "installed"
            rep.add("driver", pkg, OK, f"{ver} ({what})")
        elif pkg in needed:
            rep.add("driver", pkg, MISSING, f"needed for {what}: {install}")
        else:
            rep.add("driver", pkg, INFO, f"not installed, not needed by this config ({install})")
    return mods


# ---- coil drivers ---------------------------------------------------------------------------
def _check_nidaq(rep: DoctorReport, p: NiDaqParams) -> None:
    area = "coil driver"
    system, e = _try(lambda: importlib.import_module("nidaqmx.system").System.local())
    if e is None:
        ver, e = _try(lambda: system.driver_version)
    if e is not None:
        if type(e).__name__ == "DaqNotFoundError":
            rep.add(
                area,
                "nidaq",
                MISSING,
                "the NI-DAQmx runtime is not installed: "
                "`python -m nidaqmx installdriver` or NI's installer",
            )
        else:
            rep.add(area, "nidaq", FAIL, f"NI-DAQmx does not answer: {type(e).__name__}: {e}")
        return
    rep.add(area, "nidaq", OK, f"NI-DAQmx {ver.major_version}.{ver.minor_version} runtime")
    devs, e = _try(lambda: {d.name: d for d in system.devices})
    if e is not None:
        rep.add(area, "nidaq", FAIL, f"can not list NI devices: {e}")
        return
    seen = ", ".join(f"{n} ({getattr(d, 'product_type', '?')})" for n, d in devs.items())
    rep.add(area, "nidaq", INFO, f"NI devices: {seen or 'none'}")
    chans = [(f"ao_{a}", getattr(p, f"ao_{a}"), "ao_physical_chans") for a in "xyz"]
    chans += [(f"ai_{a}", getattr(p, f"ai_{a}"), "ai_physical_chans") for a in "xyz"]
    for key, ch, kind in chans:
        if not ch:
            continue
        dev = ch.split("/")[0]
        if dev not in devs:
            rep.add(
                area,
                "nidaq",
                FAIL,
                f"nidaq.{key} = {ch!r}: no NI device {dev!r} "
                "(is the chassis connected, the module in that slot? NI MAX shows names)",
            )
            continue
        names, e = _try(lambda d=devs[dev], k=kind: list(getattr(d, k).channel_names))
        if e is None and ch not in names:
            rep.add(area, "nidaq", FAIL, f"nidaq.{key} = {ch!r}: {dev} has {', '.join(names)}")
        else:
            rep.add(area, "nidaq", OK, f"nidaq.{key} = {ch!r} is there")
    if any(c.status == FAIL for c in rep.find(area, "nidaq")):
        return  # the channels must be right before the hardware can be asked
    pr, e = _try(lambda: nidaq.probe_protections(p))
    if e is not None:
        rep.add(area, "protections", FAIL, f"can not ask the AO module: {type(e).__name__}: {e}")
        return
    has = pr.ao_idle_zero or pr.watchdog_ms > 0
    rep.add(area, "protections", OK if has else WARN, "protections: " + pr.text())


def _check_serial(rep: DoctorReport, p: SerialAmpParams) -> None:
    area = "coil driver"
    ports, _ = _try(
        lambda: [x.device for x in importlib.import_module("serial.tools.list_ports").comports()]
    )
    rep.add(area, "serial_amp", INFO, f"serial ports: {', '.join(ports or []) or 'none listed'}")
    serial, _ = _import("serial")

    def probe() -> None:  # open and close: the amplifier's outputs are not touched
        serial.Serial(p.port, p.baud, timeout=p.timeout_s).close()

    if p.watchdog_ms:
        rep.add(area, "protections", OK, f"protections: amplifier watchdog {p.watchdog_ms} ms: yes")
    else:
        rep.add(
            area,
            "protections",
            WARN,
            "protections: none: serial_amp.watchdog_ms = 0, if the PC dies the amplifier "
            "keeps driving the coils (set a watchdog, e.g. 500 ms)",
        )
    _, e = _try(probe)
    if e is None:
        rep.add(area, "serial_amp", OK, f"serial_amp.port = {p.port!r} opens at {p.baud} baud")
    else:
        rep.add(
            area,
            "serial_amp",
            FAIL,
            f"serial_amp.port = {p.port!r} does not open: {e} "
            "(plugged in? on Linux: in the dialout group?)",
        )


def _usbtmc_match(dev: Any) -> bool:
    return any(
        i.bInterfaceClass == _USBTMC_CLASS and i.bInterfaceSubClass == _USBTMC_SUBCLASS
        for cfg in dev
        for i in cfg
    )


def _check_usbtmc(rep: DoctorReport, p: UsbtmcParams) -> None:
    area = "coil driver"
    rep.add(
        area,
        "protections",
        WARN,
        "protections: none: a function generator has no dead-man; if the PC dies its outputs "
        "stay on until switched off at the instrument",
    )
    core, e = _import("usb.core")
    if e is None:
        devs, e = _try(lambda: list(core.find(find_all=True, custom_match=_usbtmc_match)))
    if e is not None:
        rep.add(
            area,
            "generator",
            MISSING,
            f"pyusb can not reach USB: {e} "
            "(apt install libusb-1.0-0; Windows: a libusb driver via Zadig)",
        )
        return
    mine = [
        d
        for d in devs
        if (not p.vendor_id or d.idVendor == p.vendor_id)
        and (not p.product_id or d.idProduct == p.product_id)
    ]
    want = f"vendor 0x{p.vendor_id:04x}, product 0x{p.product_id:04x} (0 = any)"
    if mine:
        d = mine[0]
        rep.add(
            area,
            "generator",
            OK,
            f"USBTMC instrument {d.idVendor:04x}:{d.idProduct:04x} "
            f"{USB_VENDORS.get(d.idVendor, '')} matches usbtmc {want}".replace("  ", " "),
        )
    else:
        rep.add(
            area,
            "generator",
            FAIL,
            f"no USBTMC instrument with {want} on USB ({len(devs)} USBTMC device(s) seen)",
        )


# ---- cameras ---------------------------------------------------------------------------------
def _check_camera(rep: DoctorReport, cam: Any, what: str, clock: Any, wait_s: float) -> None:
    _, e = _try(cam.open)
    if e is not None:
        status = MISSING if isinstance(e, ImportError) else FAIL
        rep.add("camera", what, status, str(e))
        return
    try:
        name = getattr(cam, "model", "") or getattr(cam.params, "source", "")
        rep.add("camera", what, OK, f"{name} {getattr(cam, 'camera_id', '')} opened".strip())
        t0 = clock.now_ns()
        frame = None
        while frame is None and clock.now_ns() - t0 < wait_s * 1e9:
            frame, e = _try(cam.read)
            if e is not None:
                break
            if frame is None:
                clock.sleep_until(clock.now_ns() + 10_000_000)
        if frame is not None:
            h, w = frame.image.shape[:2]
            depth = "Mono8" if frame.image.ndim == 2 else "colour"
            dt_ms = (clock.now_ns() - t0) * 1e-6
            rep.add("camera", what, OK, f"first frame after {dt_ms:.0f} ms: {w} x {h} {depth}")
        else:
            why = f": {e}" if e else ""
            rep.add("camera", what, FAIL, f"opened, but no frame within {wait_s} s{why}")
    finally:
        cam.close()


# ---- USB list ----------------------------------------------------------------------------------
def usb_devices() -> tuple[list[str], str]:
    """('bus:addr vid:pid maker' lines, how they were found)."""
    core, e = _import("usb.core")
    if e is None:
        devs, e = _try(lambda: list(core.find(find_all=True)))
        if e is None:
            lines = [
                f"{d.bus:03d}:{d.address:03d} {d.idVendor:04x}:{d.idProduct:04x} "
                f"{USB_VENDORS.get(d.idVendor, '')}".rstrip()
                for d in devs
            ]
            return lines, "pyusb"
    if type(e).__name__ == "NoBackendError":
        why = "pyusb has no libusb backend: apt install libusb-1.0-0 (Windows: libusb via Zadig)"
    else:
        why = f"pyusb: {e}"
    sys_usb = Path("/sys/bus/usb/devices")
    if sys_usb.is_dir():
        lines = []
        for d in sorted(sys_usb.iterdir()):
            vid, pid = d / "idVendor", d / "idProduct"
            if vid.is_file() and pid.is_file():
                v = int(vid.read_text().strip(), 16)
                lines.append(
                    f"{d.name} {v:04x}:{pid.read_text().strip()} {USB_VENDORS.get(v, '')}".rstrip()
                )
        return lines, "/sys/bus/usb"
    return [], f"{why}; no /sys/bus/usb either"


# ---- the whole check ----------------------------------------------------------------------------
def doctor(
    config_path: str | Path, *, clock: Any = None, camera_wait_s: float = 2.0
) -> DoctorReport:
    """Check every configured device and driver; returns a DoctorReport (never raises for
    what it finds; a file that is not there or not TOML is a FAIL line)."""
    path = Path(config_path)
    rep = DoctorReport(str(path))
    if not path.is_file():
        rep.add("config", "", FAIL, f"config file not found: {path}")
        rep.unreadable = True
        return rep
    data, e = _try(lambda: tomllib.loads(path.read_text()))
    if e is not None:
        rep.add("config", "", FAIL, f"not valid TOML: {e}")
        rep.unreadable = True
        return rep
    bench = data.get("run", {}).get("backend", "sim")
    coil = data.get("coil_driver", {}).get("backend", "nidaq")
    camera = data.get("camera", {}).get("backend", "vimba")
    if bench == "sim":
        rep.summary = "the simulated bench: no hardware needed"
        needed: set[str] = {"opencv"}
    else:
        rep.summary = f"bench: coil driver {coil}, camera {camera}"
        needed = {NEEDS.get(coil, ""), NEEDS.get(camera, "")}
    _check_config(rep, path, data)
    if bench != "sim":
        for key, value, allowed in (
            ("coil_driver.backend", coil, COIL_BACKENDS),
            ("camera.backend", camera, CAMERA_BACKENDS),
        ):
            if value not in allowed:
                rep.add("config", key, FAIL, f"{key} = {value!r}: one of {', '.join(allowed)}")
    _check_drivers(rep, needed)
    if bench != "sim":
        _check_devices(rep, data, coil, camera, clock, camera_wait_s)
    lines, how = usb_devices()
    if lines:
        rep.add("usb", "", INFO, f"{len(lines)} device(s) via {how}:")
        for line in lines:
            rep.add("usb", "", INFO, "  " + line)
    else:
        rep.add("usb", "", INFO, f"no USB devices listed ({how})")
    return rep


def _params(cls: type, table: Any, prefix: str) -> Any:
    p, _ = _try(lambda: config.build(cls, table if isinstance(table, dict) else {}, prefix))
    return p


def _check_devices(rep, data, coil: str, camera: str, clock: Any, wait_s: float) -> None:
    checks = {
        "nidaq": ("nidaq", NiDaqParams, _check_nidaq),
        "serial_amp": ("serial_amp", SerialAmpParams, _check_serial),
        "generator": ("usbtmc", UsbtmcParams, _check_usbtmc),
    }
    if coil in checks:
        table, cls, check = checks[coil]
        p = _params(cls, data.get(table, {}), table + ".")
        if p is not None:  # else the config line says what is wrong with the table
            check(rep, p)
    if camera not in CAMERA_BACKENDS:
        return
    if clock is None:
        from sim_hal.clock import WallClock

        clock = WallClock()
    table = data.get("camera", {}).get(camera, {})
    p = _params(CAMERA_TABLES[camera], table, f"camera.{camera}.")
    if p is None:
        return  # the config line says what is wrong with the table
    cam = VimbaCamera(p, clock) if camera == "vimba" else OpenCVCamera(p, clock)
    _check_camera(rep, cam, camera, clock, wait_s)


def main(argv: list[str] | None = None) -> int:
    """0: everything there; 1: something missing or failing; 2: no config to read."""
    ap = argparse.ArgumentParser(prog="python -m firmware_host doctor")
    ap.add_argument("--config", required=True, help="the bench's config file")
    args = ap.parse_args(argv)
    rep = doctor(args.config)
    print(rep.text())
    if rep.unreadable:
        return 2
    return 0 if rep.ok else 1


if __name__ == "__main__":
    sys.exit(main())
