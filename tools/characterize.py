"""Speed characterization (paper Fig. 9): straight swims over B and f, eq. 7 fitted, and a
calibration file that `python -m firmware_host run --calibration FILE` loads.

    python -m tools.characterize --config configs/sim.toml --out runs/char [--quick]
        [--repeats N] [--seed N] [--swim-s S] [--set section.key=value ...]

Each swim is an ordinary run of the loop (firmware_host.session.execute) in servo mode
"fixed": the field held at one (B, f), the heading loop closed along a straight line across
the dish (alternately +x and -x, written to DIR/lines/). Its speed is the slope of the
displacement along the line against time, from the tracker's measurements in the run's
ticks.csv (never the simulator's truth), after the field has reached B and the heading has
settled (SETTLE_S). eq. 7 is then fitted to all swims (servo.speed_fit: deflection gain and
natural frequency; block length from the config; the water's drift along the line as a
nuisance, which the alternating directions separate).

Writes to DIR: calibration.toml (firmware_host.calibration), characterization.json (the
fit, every swim with its speed's standard error and, on the simulated bench, the
simulator's true parameters and the fit's error against them), fig9_displacement.png
(displacement against time per B and per f, solid measured, dashed the fitted model, as the
paper's Fig. 9), speed_fit.png (speed against B and f, error bars, the fitted eq.-7 curve
with its parameters and their uncertainty), swims/ (one run folder per swim).

The sweeps: B_SWEEP at F_FOR_B and F_SWEEP at B_FOR_F (the paper's 11 Hz and 70 G), or the
QUICK_* ones with --quick; --repeats N swims each setting N times in a row (alternating
directions), and speed_fit.png's error bars are then the sd over them (with one swim, the
standard error of its speed from its 0.5 s windows). A swim ends at its line's end or after
--swim-s seconds. The figures are drawn by tools.characterize_plots; one that fails is one
line on stderr, and the calibration stands.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_host.calibration import Calibration, write_calibration
from firmware_host.config import ConfigError
from firmware_host.session import execute, resolve_config
from servo import SpeedModelParams
from servo.speed_fit import SpeedFit, fit_speed_model
from tools.characterize_plots import window_speed_se, write_plots

try:  # a progress bar if tqdm is installed; a plain one-line progress otherwise
    from tqdm import tqdm as _tqdm
except ImportError:  # pragma: no cover - depends on the environment
    _tqdm = None

B_SWEEP = (40.0, 50.0, 60.0, 70.0, 80.0)
F_FOR_B = 11.0
F_SWEEP = (2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
B_FOR_F = 70.0
QUICK_B_SWEEP = (40.0, 60.0, 80.0)
QUICK_F_SWEEP = (5.0, 20.0, 35.0, 40.0)
SWIM_S = 4.0
QUICK_SWIM_S = 2.5
SETTLE_S = 0.4  # after B reaches its value: the heading lag (~0.3 s) and the LOS settle
LINE_HALF_MM = 40.0  # swims along y = 0 from -40 to +40 mm (or back), less in a small region
MIN_FIT_S = 0.5


@dataclass(frozen=True)
class Swim:
    """One straight swim and its measured speed."""

    b_gauss: float
    f_hz: float
    sign: float  # +1 along +x, -1 along -x
    t_s: np.ndarray  # measurement times from the first running tick, s
    disp_mm: np.ndarray  # displacement along the line from the first measurement, mm
    fit_from_s: float  # start of the speed fit window, s
    speed_mm_s: float  # slope of disp over the window
    run_dir: str
    speed_se_mm_s: float = math.nan  # standard error from the window's 0.5 s pieces

    @property
    def fit_duration_s(self) -> float:
        return float(self.t_s[-1] - self.fit_from_s)


class _Progress:
    """tqdm if available, else one line per swim on stderr."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.n, self.quiet = total, 0, quiet
        self.bar = None
        if _tqdm is not None and not quiet:
            self.bar = _tqdm(total=total, unit="swim", file=sys.stderr)

    def update(self, text: str) -> None:
        self.n += 1
        if self.bar is not None:
            self.bar.set_postfix_str(text)
            self.bar.update(1)
        elif not self.quiet:
            filled = round(20 * self.n / self.total)
            bar = "#" * filled + "." * (20 - filled)
            print(f"[{bar}] {self.n}/{self.total} {text}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _write_lines(out: Path, half_mm: float) -> dict[float, Path]:
    d = out / "lines"
    d.mkdir(parents=True, exist_ok=True)
    files = {}
    for sign, name in ((1.0, "swim_plus_x.csv"), (-1.0, "swim_minus_x.csv")):
        p = d / name
        a, b = -sign * half_mm, sign * half_mm
        p.write_text(f"x_mm,y_mm\n{a:g},0\n{b:g},0\n")
        files[sign] = p
    return files


def read_swim(run_dir: Path, b_gauss: float, f_hz: float, sign: float) -> Swim:
    """A swim's displacement and speed from its ticks.csv (tracker measurements only)."""
    t_ns, x, y, b = [], [], [], []
    t_first = None
    with open(run_dir / "ticks.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if row["state"] != "RUNNING":
                continue
            if t_first is None:
                t_first = int(float(row["t_ns"]))
            if row["lost"] in ("1", "1.0") or not row["meas_x_mm"]:
                continue
            mx, my = float(row["meas_x_mm"]), float(row["meas_y_mm"])
            if not (math.isfinite(mx) and math.isfinite(my)):
                continue
            t_ns.append(int(float(row["frame_t_ns"])))
            x.append(mx)
            y.append(my)
            b.append((int(float(row["t_ns"])), float(row["b_gauss"])))
    if t_first is None or len(t_ns) < 10:
        raise RuntimeError(f"swim {run_dir.name}: too few measurements ({len(t_ns)})")
    t = (np.asarray(t_ns, dtype=float) - t_first) * 1e-9
    disp = sign * (np.asarray(x) - x[0])  # the line is y = 0, travelled towards sign * x
    t_on = next(((tt - t_first) * 1e-9 for tt, bb in b if bb >= 0.99 * b_gauss), math.nan)
    t0 = t_on + SETTLE_S
    m = t >= t0
    if not math.isfinite(t0) or m.sum() < 10 or t[-1] - t0 < MIN_FIT_S:
        raise RuntimeError(
            f"swim {run_dir.name} (B {b_gauss:g} G, f {f_hz:g} Hz): less than {MIN_FIT_S} s "
            "of steady swimming to fit (longer --swim-s, or a longer line)"
        )
    slope = float(np.polyfit(t[m], disp[m], 1)[0])
    se = window_speed_se(t[m], disp[m])
    return Swim(b_gauss, f_hz, sign, t, disp, t0, slope, str(run_dir), se)


def sweep_settings(quick: bool, repeats: int = 1) -> list[tuple[float, float]]:
    """Every (B, f) of the sweep, each `repeats` times in a row (the swims alternate
    directions, so two repeats swim a setting both ways)."""
    bs, fs = (QUICK_B_SWEEP, QUICK_F_SWEEP) if quick else (B_SWEEP, F_SWEEP)
    one = [(b, F_FOR_B) for b in bs] + [(B_FOR_F, f) for f in fs]
    return [bf for bf in one for _ in range(max(1, repeats))]


def run_swims(
    config: str,
    out: Path,
    settings: list[tuple[float, float]],
    *,
    sets: list[str] = (),
    swim_s: float = SWIM_S,
    seed: int | None = None,
    quiet: bool = False,
) -> tuple[list[Swim], object]:
    """Swim every (B, f) setting once, alternating directions; returns (swims, base config)."""
    base = resolve_config(config, list(sets), seed=seed)
    # as long as the safety region allows, with a margin for the swimmer's overshoot
    lines = _write_lines(out, min(LINE_HALF_MM, 0.85 * base.safety.region_radius_mm))
    swims = []
    prog = _Progress(len(settings), quiet)
    try:
        for k, (b, f) in enumerate(settings):
            sign = 1.0 if k % 2 == 0 else -1.0
            sv = base.servo
            over = list(sets) + [
                'servo.mode="fixed"',
                "servo.f_schedule=false",
                f"servo.b_nominal_gauss={b!r}",
                f"servo.b_min_gauss={min(sv.b_min_gauss, b)!r}",
                f"servo.b_max_gauss={max(sv.b_max_gauss, b)!r}",
                f"servo.f_hz={f!r}",
                f"run.duration_s={swim_s!r}",
                f"sim.seed={base.sim.seed + k}",
            ]
            cfg = resolve_config(config, over, name=f"char-b{b:g}-f{f:g}")
            s, run_dir, result = execute(cfg, str(lines[sign]), out / "swims")
            if result.state.value == "SAFE":
                raise RuntimeError(f"swim B {b:g} G, f {f:g} Hz ended SAFE: {result.reason}")
            sw = read_swim(Path(run_dir), b, f, sign)
            swims.append(sw)
            prog.update(f"B {b:g} G f {f:g} Hz: {sw.speed_mm_s:.3f} mm/s")
    finally:
        prog.close()
    return swims, base


def fit_swims(swims: list[Swim], block_length_mm: float) -> SpeedFit:
    return fit_speed_model(
        [s.b_gauss for s in swims],
        [s.f_hz for s in swims],
        [s.speed_mm_s for s in swims],
        [s.sign for s in swims],
        block_length_mm=block_length_mm,
    )


def characterize(
    config: str,
    out: str | Path,
    *,
    quick: bool = False,
    repeats: int = 1,
    sets: list[str] = (),
    swim_s: float | None = None,
    seed: int | None = None,
    settings: list[tuple[float, float]] | None = None,
    quiet: bool = False,
    plots: bool = True,
) -> dict:
    """The whole characterization (module docstring); returns the report it writes."""
    if repeats < 1:
        raise ValueError(f"--repeats {repeats}: at least 1 swim per setting")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = settings or sweep_settings(quick, repeats)
    swim_s = swim_s if swim_s is not None else (QUICK_SWIM_S if quick else SWIM_S)
    swims, base = run_swims(config, out, settings, sets=sets, swim_s=swim_s, seed=seed, quiet=quiet)
    prior = base.servo.model
    fit = fit_swims(swims, prior.block_length_mm)
    fn = fit.natural_freq_hz if fit.natural_freq_identified else prior.natural_freq_hz
    params = SpeedModelParams(fit.deflection_gain_mm_per_gauss, fn, prior.block_length_mm)
    model = fit.model()
    swim_rows = [
        {
            "b_gauss": s.b_gauss,
            "f_hz": s.f_hz,
            "direction_deg": 0.0 if s.sign > 0 else 180.0,
            "fit_duration_s": round(s.fit_duration_s, 3),
            "speed_mm_s": round(s.speed_mm_s, 5),
            "model_speed_mm_s": round(
                model.speed_mm_s(s.b_gauss, s.f_hz) + fit.drift_mm_s * s.sign, 5
            ),
        }
        for s in swims
    ]
    fit_info = {
        "rms_residual_mm_s": round(fit.rms_residual_mm_s, 5),
        "drift_along_mm_s": round(fit.drift_mm_s, 5),
        "deflection_gain_sd_mm_per_gauss": float(f"{fit.deflection_gain_sd_mm_per_gauss:.4g}"),
        "natural_freq_sd_hz": float(f"{fit.natural_freq_sd_hz:.4g}"),
        "natural_freq_identified": fit.natural_freq_identified,
        "swims": len(swims),
    }
    cal = Calibration(params, str(config), fit_info, tuple(swim_rows))
    cal_path = write_calibration(out / "calibration.toml", cal)
    report = {
        "calibration_file": str(cal_path),
        "model": {
            "deflection_gain_mm_per_gauss": params.deflection_gain_mm_per_gauss,
            "natural_freq_hz": params.natural_freq_hz,
            "block_length_mm": params.block_length_mm,
        },
        "fit": fit_info,
        "prior_model": {
            "deflection_gain_mm_per_gauss": prior.deflection_gain_mm_per_gauss,
            "natural_freq_hz": prior.natural_freq_hz,
        },
        "swims": [
            dict(r, speed_se_mm_s=_round_or_none(s.speed_se_mm_s, 5), run_dir=s.run_dir)
            for r, s in zip(swim_rows, swims, strict=True)
        ],
    }
    if base.run.backend == "sim":
        sw = base.sim.swimmer
        g_true = sw.effective_deflection_gain_mm_per_gauss
        report["sim_truth"] = {
            "effective_deflection_gain_mm_per_gauss": g_true,
            "natural_freq_hz": sw.natural_freq_hz,
            "deflection_gain_error_pct": round(
                100.0 * (params.deflection_gain_mm_per_gauss / g_true - 1.0), 3
            ),
            "natural_freq_error_pct": round(100.0 * (fn / sw.natural_freq_hz - 1.0), 3),
        }
    (out / "characterization.json").write_text(json.dumps(report, indent=2) + "\n")
    if plots:
        for line in write_plots(swims, fit, out, F_FOR_B, B_FOR_F):
            print(f"tools.characterize: {line}", file=sys.stderr)
    return report


def _round_or_none(v: float, nd: int) -> float | None:
    return round(v, nd) if math.isfinite(v) else None  # JSON has no NaN


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tools.characterize", description=__doc__.split("\n")[0]
    )
    p.add_argument("--config", required=True, help="TOML bench config (configs/sim.toml)")
    p.add_argument("--out", required=True, help="folder for the calibration, plots and swims")
    p.add_argument("--quick", action="store_true", help="a reduced sweep of short swims")
    p.add_argument("--swim-s", type=float, help="longest swim, s (default 4, quick 2.5)")
    p.add_argument(
        "--repeats", type=int, default=1, help="swims per setting, alternating (error bars: sd)"
    )
    p.add_argument("--seed", type=int, help="simulator seed of the first swim (sim.seed)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = p.parse_args(argv)
    try:
        rep = characterize(
            args.config, args.out, quick=args.quick, sets=args.set, swim_s=args.swim_s,
            seed=args.seed, repeats=args.repeats,
        )  # fmt: skip
    except (ConfigError, ValueError) as e:
        print(f"tools.characterize: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        print(f"tools.characterize: {e}", file=sys.stderr)
        return 1
    m, f = rep["model"], rep["fit"]
    kept = ", not identified: the prior f_n kept"
    line = (
        f"deflection gain {m['deflection_gain_mm_per_gauss']:.6f} mm/G "
        f"(sd {f['deflection_gain_sd_mm_per_gauss']:.2g}), f_n {m['natural_freq_hz']:.2f} Hz "
        f"(sd {f['natural_freq_sd_hz']:.2g}{'' if f['natural_freq_identified'] else kept}), "
        f"rms residual {f['rms_residual_mm_s']:.3f} mm/s"
    )
    if "sim_truth" in rep:
        t = rep["sim_truth"]
        line += (
            f"; simulator: {t['effective_deflection_gain_mm_per_gauss']:.6f} mm/G "
            f"({t['deflection_gain_error_pct']:+.2f} %), {t['natural_freq_hz']:.2f} Hz "
            f"({t['natural_freq_error_pct']:+.2f} %)"
        )
    print(line)
    print(f"calibration: {rep['calibration_file']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
