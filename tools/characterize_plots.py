"""The figures of tools.characterize (paper Fig. 9): displacement against time per setting,
and speed against B and f with the fitted eq.-7 curve.

    fig9_displacement.png  (a) per B at the B sweep's f, (b) per f at the f sweep's B: solid
                           the tracker's displacement, dashed the fitted model over the fit
                           window (eq. 7 + the drift along that swim)
    speed_fit.png          (a) speed against B, (b) speed against f: each setting's mean
                           speed with the drift removed, error bars the swims' spread (the sd
                           over repeated swims, or with one swim the standard error of its
                           speed from its 0.5 s windows), the fitted eq.-7 curve with its
                           parameters and their 1-sigma uncertainty in the legend

Each `*_figure` returns the matplotlib Figure unsaved (the tests read it). Not RT-safe."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from servo.speed_fit import SpeedFit

DPI = 100


def _group(swims, key_fixed: str, fixed: float, exclude_f: float | None = None) -> list:
    out = [s for s in swims if getattr(s, key_fixed) == fixed]
    if exclude_f is not None:
        out = [s for s in out if s.f_hz != exclude_f]
    return out


def plus_minus(value: float, sd: float, unit: str) -> str:
    """'value ± sd unit', sd to 2 significant digits and the value to the same decimals."""
    if not (math.isfinite(sd) and sd > 0):
        return f"{value:.4g} {unit} (sd unknown)"
    d = max(0, 1 - math.floor(math.log10(sd)))
    return f"{value:.{d}f} ± {sd:.{d}f} {unit}"


def fit_label(fit: SpeedFit) -> str:
    """The fitted parameters and their 1-sigma uncertainty, with units, for a legend."""
    g = "g = " + plus_minus(
        fit.deflection_gain_mm_per_gauss, fit.deflection_gain_sd_mm_per_gauss, "mm/G"
    )
    if fit.natural_freq_identified:
        fn = "f_n = " + plus_minus(fit.natural_freq_hz, fit.natural_freq_sd_hz, "Hz")
    else:
        fn = f"f_n not identified (bound {fit.natural_freq_hz:.1f} Hz)"
    return (
        f"eq. 7 fitted: {g},\n{fn}; L = {fit.block_length_mm:g} mm (given);\n"
        f"drift {fit.drift_mm_s:+.3f} mm/s, rms residual {fit.rms_residual_mm_s:.3f} mm/s"
    )


def displacement_figure(swims, fit: SpeedFit, f_for_b: float, b_for_f: float) -> Figure:
    """Paper Fig. 9: displacement against time, (a) per B, (b) per f."""
    model = fit.model()
    fig = Figure(figsize=(11.0, 4.4), dpi=DPI)
    axes = fig.subplots(1, 2)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.88, bottom=0.12, wspace=0.2)
    for ax, group, label, title in (
        (axes[0], _group(swims, "f_hz", f_for_b), lambda s: f"B = {s.b_gauss:g} G",
         f"(a) f = {f_for_b:g} Hz, B swept"),
        (axes[1], _group(swims, "b_gauss", b_for_f, exclude_f=f_for_b),
         lambda s: f"f = {s.f_hz:g} Hz", f"(b) B = {b_for_f:g} G, f swept"),
    ):  # fmt: skip
        colour: dict[str, str] = {}  # one colour per setting: repeated swims share it
        for s in sorted(group, key=lambda s: (s.b_gauss, s.f_hz)):
            name = label(s)
            first = name not in colour
            c = colour.setdefault(name, f"C{len(colour) % 10}")
            ax.plot(s.t_s, s.disp_mm, "-", color=c, lw=1.4, label=name if first else None)
            # the fitted model (eq. 7 + the drift along this swim), through the measured
            # displacement at the start of the fit window
            v = model.speed_mm_s(s.b_gauss, s.f_hz) + fit.drift_mm_s * s.sign
            d0 = float(np.interp(s.fit_from_s, s.t_s, s.disp_mm))
            tt = np.array([s.fit_from_s, s.t_s[-1]])
            ax.plot(tt, d0 + v * (tt - s.fit_from_s), "--", color=c, lw=1.0)
        ax.plot([], [], "k-", lw=1.4, label="measured (tracker)")
        ax.plot([], [], "k--", lw=1.0, label="fitted model")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("displacement along the line (mm)")
        ax.set_title(title, fontsize=10, loc="left")
        ax.legend(fontsize=8, ncol=2)
        ax.grid(alpha=0.3)
    fig.suptitle("Straight swims (paper Fig. 9)", fontsize=11)
    return fig


def setting_speeds(group, key: str, drift_mm_s: float):
    """Per setting (sorted by key): (x, mean speed with the drift removed, error bar, swims).
    The error bar is the sd over the setting's swims, or with one swim its own standard
    error (Swim.speed_se_mm_s)."""
    by: dict[float, list] = {}
    for s in group:
        by.setdefault(float(getattr(s, key)), []).append(s)
    xs, vs, es, ns = [], [], [], []
    for x in sorted(by):
        v = np.array([s.speed_mm_s - drift_mm_s * s.sign for s in by[x]])
        xs.append(x)
        vs.append(float(v.mean()))
        es.append(float(v.std(ddof=1)) if len(v) > 1 else float(by[x][0].speed_se_mm_s))
        ns.append(len(v))
    return np.array(xs), np.array(vs), np.array(es), np.array(ns)


def speed_fit_figure(swims, fit: SpeedFit, f_for_b: float, b_for_f: float) -> Figure:
    """Speed against B and against f, with error bars and the fitted eq.-7 curve."""
    model = fit.model()
    fig = Figure(figsize=(11.0, 4.6), dpi=DPI)
    axes = fig.subplots(1, 2)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.88, bottom=0.12, wspace=0.2)
    for ax, group, key, fixed, title in (
        (axes[0], _group(swims, "f_hz", f_for_b), "b_gauss", f_for_b,
         f"(a) speed against B at f = {f_for_b:g} Hz"),
        (axes[1], _group(swims, "b_gauss", b_for_f, exclude_f=f_for_b), "f_hz", b_for_f,
         f"(b) speed against f at B = {b_for_f:g} G"),
    ):  # fmt: skip
        ax.set_title(title, fontsize=10, loc="left")
        ax.set_xlabel("B (G)" if key == "b_gauss" else "f (Hz)")
        ax.set_ylabel("speed (mm/s)")
        ax.grid(alpha=0.3)
        if not group:
            ax.text(0.5, 0.5, "no swims in this sweep", ha="center", transform=ax.transAxes)
            continue
        xs, vs, es, ns = setting_speeds(group, key, fit.drift_mm_s)
        spread = (
            f"sd of {ns.min()}-{ns.max()} swims" if ns.min() != ns.max()
            else f"sd of {ns[0]} swims" if ns[0] > 1 else "s.e. within the swim"
        )  # fmt: skip
        ax.errorbar(xs, vs, yerr=np.where(np.isfinite(es), es, 0.0), fmt="o", ms=5, capsize=4,
                    color="C0", label=f"measured, drift removed (± {spread})")  # fmt: skip
        lo, hi = float(xs.min()), float(xs.max())
        grid = np.linspace(max(0.5 * lo, 1e-3), 1.1 * hi, 300)
        if key == "b_gauss":
            curve = [model.speed_mm_s(g, fixed) for g in grid]
        else:
            curve = [model.speed_mm_s(fixed, g) for g in grid]
            if fit.natural_freq_identified:
                ax.axvline(fit.natural_freq_hz, color="0.5", ls=":", lw=1.0,
                           label=f"f_n = {fit.natural_freq_hz:.2f} Hz")  # fmt: skip
        ax.plot(grid, curve, "-", color="C3", lw=1.5, label=fit_label(fit))
        ax.set_ylim(bottom=0.0, top=1.45 * max(max(curve), float(np.max(vs + np.nan_to_num(es)))))
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle("Swim speed and the eq.-7 fit", fontsize=11)
    return fig


def write_plots(swims, fit: SpeedFit, out: Path, f_for_b: float, b_for_f: float) -> list[str]:
    """fig9_displacement.png and speed_fit.png into out; returns the lines of the ones that
    failed (the calibration stands without them). Never raises for a figure."""
    failed = []
    for name, make in (
        ("fig9_displacement.png", displacement_figure),
        ("speed_fit.png", speed_fit_figure),
    ):
        try:
            make(swims, fit, f_for_b, b_for_f).savefig(Path(out) / name, dpi=DPI)
        except Exception as e:  # a figure is never worth the calibration: one line instead
            failed.append(f"plot {name} not written: {type(e).__name__}: {str(e)[:200]}")
    return failed


def window_speed_se(t_s: np.ndarray, disp_mm: np.ndarray, window_s: float = 0.5) -> float:
    """Standard error of a swim's speed from the slopes of its consecutive windows:
    sd / sqrt(k) over k >= 2 windows of window_s (NaN with fewer)."""
    if len(t_s) < 4 or t_s[-1] - t_s[0] < 2 * window_s:
        return math.nan
    k = int((t_s[-1] - t_s[0]) // window_s)
    edges = t_s[0] + window_s * np.arange(k + 1)
    slopes = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (t_s >= a) & (t_s < b)
        if m.sum() >= 3:
            slopes.append(float(np.polyfit(t_s[m], disp_mm[m], 1)[0]))
    if len(slopes) < 2:
        return math.nan
    return float(np.std(slopes, ddof=1) / math.sqrt(len(slopes)))
