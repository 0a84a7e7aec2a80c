"""The server's check of every command from the page (docs/console_protocol.md): a message
that passes becomes a commands.Command for the slot; any other is answered with the reason
and nothing is forwarded. The loop checks again (defence in depth).

Limits come from the config: B within [servo] b_min..b_max (or 0: release), f within
[servo] f_min..f_max, paths inside safety.region_radius_mm after px -> mm through the camera
map, boxes and points inside the frame, at most 4096 points.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path as FsPath

import numpy as np

from firmware_host.commands import Command, Kind
from firmware_host.console.slot import MAX_POINTS
from hal import CameraCalibration
from servo.path_files import load_path

MAX_UPLOAD_CHARS = 2_000_000  # a drawing's file, not a data set

PATH_NAMES = ("O", "N", "line", "square", "figure8")
_NO_ARGS = {Kind.ESTOP, Kind.REARM, Kind.START, Kind.PAUSE, Kind.STOP, Kind.HEARTBEAT}


@dataclass(frozen=True)
class Limits:
    """What the server checks commands against, and what the page is told in `hello`."""

    image_w_px: int = 1280
    image_h_px: int = 1024
    b_min_gauss: float = 20.0
    b_max_gauss: float = 80.0
    f_min_hz: float = 2.0
    f_max_hz: float = 30.0
    f_nominal_hz: float = 11.0
    region_radius_mm: float = 48.0
    heartbeat_ms: float = 300.0
    rate_hz: float = 100.0
    paths: tuple[str, ...] = PATH_NAMES
    path_scale: str = "fit"  # run.path_scale: how an uploaded SVG is sized
    camera_map: dict = field(default_factory=lambda: asdict(CameraCalibration()))

    @classmethod
    def from_config(cls, cfg, image_shape: tuple[int, int], heartbeat_ms: float = 300.0):
        """From a BenchConfig and the camera image's (h, w)."""
        s = cfg.servo
        return cls(
            image_w_px=int(image_shape[1]),
            image_h_px=int(image_shape[0]),
            b_min_gauss=s.b_min_gauss,
            b_max_gauss=s.b_max_gauss,
            f_min_hz=s.f_min_hz,
            f_max_hz=s.f_max_hz,
            f_nominal_hz=s.f_hz,
            region_radius_mm=cfg.safety.region_radius_mm,
            heartbeat_ms=getattr(cfg.run, "console_heartbeat_ms", heartbeat_ms),
            rate_hz=cfg.run.rate_hz,
            path_scale=cfg.run.path_scale,
            camera_map=asdict(cfg.camera_map),
        )

    def to_json(self) -> dict:
        d = asdict(self)
        d["paths"] = list(self.paths)
        return d

    @classmethod
    def from_json(cls, d: dict) -> Limits:
        return cls(**{**d, "paths": tuple(d["paths"])})

    def calibration(self) -> CameraCalibration:
        return CameraCalibration(**self.camera_map)


class Invalid(ValueError):
    """A command refused by the server; the message goes back to the page in the ack."""


def _finite(args: list, n: int, kind: Kind) -> list[float]:
    if len(args) != n:
        raise Invalid(f"{kind.name}: expected {n} args, got {len(args)}")
    try:
        vals = [float(a) for a in args]
    except (TypeError, ValueError):
        raise Invalid(f"{kind.name}: args must be numbers, got {args!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise Invalid(f"{kind.name}: args must be finite, got {args!r}")
    return vals


def _flag(args: list, kind: Kind) -> tuple[float]:
    (on,) = _finite(args, 1, kind)
    if on not in (0.0, 1.0):
        raise Invalid(f"{kind.name}: arg must be 0 or 1, got {on:g}")
    return (on,)


def _inside_frame(lim: Limits, u: float, v: float, what: str) -> None:
    if not (0.0 <= u <= lim.image_w_px and 0.0 <= v <= lim.image_h_px):
        raise Invalid(
            f"{what} ({u:.0f}, {v:.0f}) px outside the frame {lim.image_w_px} x {lim.image_h_px}"
        )


def _points_mm(lim: Limits, cam: CameraCalibration, points_px) -> np.ndarray:
    if not isinstance(points_px, list) or not points_px:
        raise Invalid("SET_PATH: points_px must be a non-empty list of [u, v]")
    if len(points_px) > MAX_POINTS:
        raise Invalid(f"SET_PATH: at most {MAX_POINTS} points, got {len(points_px)}")
    try:
        px = np.array(points_px, dtype=np.float64)
    except (TypeError, ValueError):
        raise Invalid("SET_PATH: points_px must be a list of [u, v] numbers") from None
    if px.ndim != 2 or px.shape[1] != 2 or not np.isfinite(px).all():
        raise Invalid("SET_PATH: points_px must be a list of finite [u, v] pairs")
    if len(px) < 2:
        raise Invalid("SET_PATH: a path needs at least 2 points")
    mm = np.array([cam.to_mm(u, v) for u, v in px])
    r = np.hypot(mm[:, 0], mm[:, 1])
    if (r > lim.region_radius_mm).any():
        i = int(np.argmax(r))
        raise Invalid(
            f"SET_PATH: point {i} at ({mm[i, 0]:.1f}, {mm[i, 1]:.1f}) mm is {r[i]:.1f} mm from "
            f"the dish centre, outside safety.region_radius_mm {lim.region_radius_mm:g} mm"
        )
    steps = np.hypot(*np.diff(mm, axis=0).T)
    if (steps <= 1e-6).any():
        raise Invalid(f"SET_PATH: point {int(np.argmax(steps <= 1e-6)) + 1} repeats the one before")
    return mm


def _uploaded_mm(lim: Limits, name: str, text: object) -> np.ndarray:
    """An uploaded path file (its text), read by servo.path_files as `run --path FILE` reads
    it (CSV in world mm; SVG scaled into the dish), checked inside the dish; (k, 2) mm."""
    suffix = FsPath(name).suffix.lower()
    if suffix not in (".csv", ".svg"):
        raise Invalid(f"SET_PATH: upload a .csv or .svg file, not {name[:60]!r}")
    if not isinstance(text, str) or len(text) > MAX_UPLOAD_CHARS:
        raise Invalid(
            f"SET_PATH: {name[:60]}: the file must be text of at most {MAX_UPLOAD_CHARS} characters"
        )
    with tempfile.TemporaryDirectory(prefix="console-upload-") as d:
        f = FsPath(d) / f"upload{suffix}"
        f.write_text(text, encoding="utf-8")
        try:
            path = load_path(f, scale=lim.path_scale, max_radius_mm=lim.region_radius_mm)
        except ValueError as e:
            raise Invalid(f"SET_PATH: {name[:60]}: {str(e).replace(str(f), name[:60])}") from None
    mm = np.asarray(path.points_mm, dtype=np.float64)
    if path.closed:  # the loop follows the points as given: close the loop explicitly
        mm = np.vstack([mm, mm[:1]])
    if len(mm) > MAX_POINTS:
        raise Invalid(f"SET_PATH: {name[:60]} flattens to {len(mm)} points, at most {MAX_POINTS}")
    r = np.hypot(mm[:, 0], mm[:, 1])
    if (r > lim.region_radius_mm).any():
        i = int(np.argmax(r))
        raise Invalid(
            f"SET_PATH: {name[:60]}: point {i} is {r[i]:.1f} mm from the dish centre, outside "
            f"safety.region_radius_mm {lim.region_radius_mm:g} mm"
        )
    return mm


def check(msg: dict, lim: Limits, cam: CameraCalibration, seq: int, t_ns: int) -> Command:
    """The page's `cmd` message as a Command with the server's own seq and arrival time;
    raises Invalid with an operator-readable reason."""
    try:
        kind = Kind[str(msg.get("kind"))]
    except KeyError:
        raise Invalid(f"unknown command kind {msg.get('kind')!r}") from None
    args = msg.get("args") or []
    if not isinstance(args, list):
        raise Invalid(f"{kind.name}: args must be a list")
    name, points = "", None
    if kind in _NO_ARGS:
        vals: tuple[float, ...] = ()
    elif kind in (Kind.MANUAL, Kind.RECORD):
        vals = _flag(args, kind)
    elif kind is Kind.MANUAL_INPUT:
        b, direction, f, held = _finite(args, 4, kind)
        if b != 0.0 and not lim.b_min_gauss <= b <= lim.b_max_gauss:
            raise Invalid(
                f"MANUAL_INPUT: B {b:g} G outside servo.b_min_gauss..b_max_gauss "
                f"{lim.b_min_gauss:g}..{lim.b_max_gauss:g} G (or 0)"
            )
        if not lim.f_min_hz <= f <= lim.f_max_hz:
            raise Invalid(
                f"MANUAL_INPUT: f {f:g} Hz outside servo.f_min_hz..f_max_hz "
                f"{lim.f_min_hz:g}..{lim.f_max_hz:g} Hz"
            )
        if held not in (0.0, 1.0):
            raise Invalid(f"MANUAL_INPUT: dead_man_held must be 0 or 1, got {held:g}")
        vals = (b, math.remainder(direction, 2 * math.pi), f, held)
    elif kind is Kind.SELECT_POINT:
        u, v = _finite(args, 2, kind)
        _inside_frame(lim, u, v, "SELECT_POINT: point")
        vals = (u, v)
    elif kind is Kind.SELECT_BOX:
        u, v, w, h = _finite(args, 4, kind)
        if w < 2 or h < 2:
            raise Invalid(f"SELECT_BOX: box {w:.0f} x {h:.0f} px too small (2 px at least)")
        _inside_frame(lim, u, v, "SELECT_BOX: corner")
        _inside_frame(lim, u + w, v + h, "SELECT_BOX: corner")
        vals = (u, v, w, h)
    elif kind is Kind.SET_PATH:
        vals = ()
        if msg.get("points_px"):
            name = str(msg.get("name") or "drawn")[:31]
            points = _points_mm(lim, cam, msg["points_px"])
        elif msg.get("text") is not None:  # an uploaded .csv / .svg file, parsed here
            name = str(msg.get("name") or "upload")
            points = _uploaded_mm(lim, name, msg["text"])
            name = name[:31]
        else:
            name = str(msg.get("name", ""))
            if name not in lim.paths:
                raise Invalid(f"SET_PATH: unknown path {name!r}; known: {', '.join(lim.paths)}")
    else:  # a Kind added without a check here: refuse rather than forward unchecked
        raise Invalid(f"{kind.name}: not accepted by this server")
    return Command(seq=seq, kind=kind, args=vals, name=name, points_mm=points, t_ns=t_ns)
