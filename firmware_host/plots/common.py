"""What every run figure shares: the decimated columns, the run's facts read from its
resolved config.toml, the time axis, the turn-in-place shading, and saving.

Figures are built on matplotlib.figure.Figure directly (no pyplot state: nothing to close,
nothing shared between two runs drawn in one process) and rendered by the Agg canvas, so no
screen is needed on a lab server or CI. Not RT-safe: after the run only."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from firmware_host.ticklog import PHASE_NAMES

MAX_POINTS = 200_000  # ticks per line or histogram drawn
DPI = 100
TURN = PHASE_NAMES.index("turn")
DEFAULT_CORNER_RAD = math.radians(45.0)  # servo.corner_angle_rad's default
# Every title at the top of its axes, given (set_title(..., y=TITLE_Y)): matplotlib would
# otherwise place it at draw time from the tight boxes of the axes' tick labels, a third of
# a figure's drawing time, to put it where it is anyway (no axes has ticks on top)
TITLE_Y = 1.0


class Every:
    """Every k-th row of a table's columns (k so that at most MAX_POINTS remain): a long run
    is drawn from a memmap of records.npy without loading it whole.

    table: anything with `.n` and `.col(name)` (a TickLog's TableView, a test's columns)."""

    def __init__(self, table, max_points: int | None = None) -> None:
        self._t = table
        self.step = max(1, -(-table.n // (max_points or MAX_POINTS)))
        self.n = len(range(0, table.n, self.step))

    def col(self, name: str) -> np.ndarray:
        return np.asarray(self._t.col(name)[:: self.step], dtype=np.float64)

    def has(self, name: str) -> bool:
        """The column exists and holds at least one measured (finite) value."""
        try:
            return bool(np.isfinite(self.col(name)).any())
        except KeyError:
            return False


@dataclass(frozen=True)
class RunInfo:
    """The facts of a run the figures need beside its ticks, from its config.toml.

    dish_radius_mm: the simulated dish's wall (None on a real bench: the config does not
    know the dish there); region_radius_mm: safety.region_radius_mm; corner_angle_rad: a
    vertex turning by more than this is a turn-in-place corner (servo.corner_angle_rad)."""

    rate_hz: float
    dish_radius_mm: float | None = None
    region_radius_mm: float | None = None
    corner_angle_rad: float = DEFAULT_CORNER_RAD

    @classmethod
    def from_run_dir(cls, run_dir: Path, rate_hz: float) -> RunInfo:
        """Read run_dir/config.toml; a missing or unreadable file gives the defaults (the
        figures are then drawn without the dish)."""
        try:
            cfg = tomllib.loads((Path(run_dir) / "config.toml").read_text())
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
            return cls(rate_hz)
        run, sim = cfg.get("run", {}), cfg.get("sim", {})
        dish = sim.get("dish_radius_mm") if run.get("backend", "sim") == "sim" else None
        return cls(
            rate_hz=rate_hz,
            dish_radius_mm=_float_or_none(dish),
            region_radius_mm=_float_or_none(cfg.get("safety", {}).get("region_radius_mm")),
            corner_angle_rad=_float_or_none(cfg.get("servo", {}).get("corner_angle_rad"))
            or DEFAULT_CORNER_RAD,
        )


def _float_or_none(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) and f > 0 else None


def time_s(t: Every, rate_hz: float) -> np.ndarray:
    """Loop time of each drawn row from the run's first tick, s (t_ns; tick / rate when the
    table has no t_ns)."""
    if t.has("t_ns"):
        t_ns = t.col("t_ns")
        return (t_ns - t_ns[np.isfinite(t_ns)][0]) * 1e-9
    return np.arange(t.n) * t.step / rate_hz


def position(t: Every) -> tuple[np.ndarray, np.ndarray, str]:
    """The swimmer's position to judge: the simulator's truth where there is one, else the
    Kalman estimate (a real bench). Returns (x_mm, y_mm, which)."""
    if t.has("true_x_mm"):
        return t.col("true_x_mm"), t.col("true_y_mm"), "true"
    return t.col("est_x_mm"), t.col("est_y_mm"), "estimate"


def heading_deg(t: Every) -> tuple[np.ndarray, str]:
    if t.has("true_heading_deg"):
        return t.col("true_heading_deg"), "true"
    return t.col("est_heading_deg"), "estimate"


def wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def shade_turns(ax: Axes, ts: np.ndarray, phase: np.ndarray, label: str | None = None) -> bool:
    """Grey bands over the turn-in-place phases; returns whether there was one."""
    turn = phase == TURN
    if not turn.any():
        return False
    ax.fill_between(
        ts, 0, 1, where=turn, transform=ax.get_xaxis_transform(), color="0.88", lw=0,
        label=label, zorder=0,
    )  # fmt: skip
    return True


def new_figure(w_in: float, h_in: float) -> Figure:
    return Figure(figsize=(w_in, h_in), dpi=DPI)


def save(fig: Figure, path: Path) -> None:
    fig.savefig(path, dpi=DPI)
