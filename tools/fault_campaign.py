"""`python -m tools.fault_campaign --config configs/sim.toml --out DIR [--quick] [--set K=V]`:
every injected fault once, and a table of what the safety chain did about each (issue 11,
sec. 6).

Rows (each fault in its own run under DIR):
    sim faults       sim_hal.faults on the simulated bench through session.execute: camera
                     timeout, stale frame, camera error, tracker lost, miss streak, hard
                     limit, region, no progress, coil error, exception, SIGTERM, SIGINT
    amp hang/garbage the serial amplifier driver against the pty emulator
                     (sim_hal.amp_emulator): no replies at all / a garbage line before a reply
    disk full        the run's log files fail with ENOSPC after a few rows (a 200 kB tmpfs
                     when running as root and `mount` works; else an injected failing write)
    unwritable out   --out names a file
    double SIGINT    `python -m firmware_host run --realtime` in a subprocess, SIGINT twice
                     30 ms apart (not in --quick)
    SIGKILL + emu    a subprocess driving the emulator's amplifier is SIGKILLed; the emulator
                     (in this process) reports when its output went off (not in --quick)
    corrupt replay   1 s recorded from the simulated camera, cut to 60 %, replayed (not in
                     --quick)
    NI underflow,    NiDaqCoilDriver on the fake DAQmx task model through Safety
    NI zero failed   (tools.campaign_ni)

Columns: fault, state reached, ticks to zero (from the fault's tick to the first tick not
RUNNING), zero confirmed (every zero the driver was asked for confirmed), rows lost (ticks
run minus rows in ticks.csv), exit code (firmware_host.exit_codes), seconds until the
emulated output was off, traceback seen (stderr scanned for "Traceback"), note.
Written as DIR/campaign.md and DIR/campaign.csv. Exit 0 when no row shows a traceback and no
row ends with an unconfirmed zero that it did not report (NOT_ZERO, exit 4); else 1.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import errno
import io
import os
import shutil
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from firmware_host import exit_codes, session
from firmware_host.exit_codes import ExitCode
from hal import SinusoidSet, ZeroReport
from sim_hal.faults import inject
from tracker import PoseEstimator

START_NS = 200_000_000  # a fault begins this long after the first coil write
DURATION_S = 1.0
# every watchdog limit but the one under test widened, as tests/firmware_host/fault_runs.py
WIDE = [
    "safety.camera_timeout_s=1.0",
    "safety.stale_frame_s=1.0",
    "safety.lost_timeout_s=1.0",
    "safety.tick_hard_limit_ms=1000",
    "safety.max_miss_streak=1000",
]
# name -> (FaultyCamera kind, its keyword arguments, config overrides)
SIM_FAULTS: dict[str, tuple[str, dict, list[str]]] = {
    "camera timeout": ("freeze", {}, ["safety.camera_timeout_s=0.1"]),
    "stale frame": ("stale", {}, []),
    "camera error": ("error", {}, []),
    "tracker lost": ("blank", {}, ["safety.lost_timeout_s=0.1"]),
    "miss streak": ("stall", {"stall_ns": 12_000_000, "count": 3}, ["safety.max_miss_streak=3"]),
    "hard limit": ("stall", {"stall_ns": 30_000_000}, ["safety.tick_hard_limit_ms=25"]),
    "region": ("push", {"push_mm": 0.4}, ["safety.region_radius_mm=24"]),
    "no progress": ("hold", {}, ["safety.progress_timeout_s=0.3", "safety.progress_min_mm=0.1"]),
    "coil error": ("none", {}, []),
    "exception": ("none", {}, []),
    "SIGTERM": ("signal", {}, []),
    "SIGINT": ("signal", {"signum": signal.SIGINT}, []),
}
QUICK_SIM = ("camera timeout", "coil error", "SIGTERM")


@dataclass
class Row:
    fault: str
    state: str = "-"
    ticks_to_zero: str = "-"
    zero_confirmed: str = "-"
    rows_lost: str = "-"
    exit_code: str = "-"
    output_off_s: str = "-"
    traceback: str = "no"
    note: str = ""

    @property
    def silent_unconfirmed(self) -> bool:
        """A zero not confirmed, yet the run did not end NOT_ZERO / exit 4: the bad case."""
        return self.zero_confirmed == "NO" and self.exit_code != str(int(ExitCode.NOT_ZERO))


class ReportingCoils:
    """Wraps a coil driver and keeps every answer its safe() gave (what Safety was told)."""

    def __init__(self, coils) -> None:
        self.coils = coils
        self.reports: list[ZeroReport | None] = []
        if hasattr(coils, "measured_amp_a"):
            self.measured_amp_a = coils.measured_amp_a

    def open(self) -> None:
        self.coils.open()

    def arm(self) -> None:
        self.coils.arm()

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> None:
        self.coils.write(currents, t_apply_ns)

    def safe(self):
        r = self.coils.safe()
        self.reports.append(r)
        return r

    def close(self) -> None:
        self.coils.close()

    def confirmed(self) -> str:
        if not self.reports:
            return "-"
        ok = all(isinstance(r, ZeroReport) and r.confirmed for r in self.reports)
        return "yes" if ok else "NO"


@contextlib.contextmanager
def _patched(obj, name: str, value):
    old = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, old)


def _capture(fn: Callable[[], object]) -> tuple[object, str, str]:
    """fn() with stdout and stderr captured; an exception escaping is a traceback seen."""
    out, err = io.StringIO(), io.StringIO()
    result: object = None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            result = fn()
        except BaseException:  # noqa: BLE001 - exactly what the campaign looks for
            err.write(traceback.format_exc())
    return result, out.getvalue(), err.getvalue()


def _note(reason: str | None, limit: int = 100) -> str:
    """The cause in a reason, cut to a table cell: a NOT_ZERO reason keeps what led to it."""
    r = reason or ""
    if r.startswith("COILS NOT CONFIRMED ZERO") and "(after " in r:
        head, cause = r.split(" (after ", 1)
        r = f"{cause.removesuffix(')')} -> {head}"
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _csv_rows(path: Path) -> int:
    try:
        with open(path, newline="") as f:
            return max(0, sum(1 for _ in f) - 1)
    except OSError:
        return 0


# ---- simulated faults through the whole loop ----------------------------------------------


def sim_fault(name: str, config: str, out: Path, user_sets: tuple[str, ...] = ()) -> Row:
    cam_kind, kw, sets = SIM_FAULTS[name]
    cfg = session.resolve_config(config, [*user_sets, f"run.duration_s={DURATION_S}", *WIDE, *sets])
    made: dict[str, object] = {}
    real_build = session.build_devices

    def build(c, start):
        dev = real_build(c, start)
        trig, dev.camera, faulty = inject(
            dev.truth.__self__, dev.camera, dev.coils, cam_kind, kw,
            coil_fail=name == "coil error", after_start_ns=START_NS,
        )  # fmt: skip
        made["camera"], made["faulty"], made["trigger"] = dev.camera, faulty, trig
        made["coils"] = dev.coils = ReportingCoils(faulty)
        return dev

    class Exploding(PoseEstimator):
        def update(self, meas):
            trig = made["trigger"]
            if name == "exception" and trig.due():
                made.setdefault("fired_ns", trig.clock.now_ns())
                raise RuntimeError("filter diverged (injected)")
            return super().update(meas)

    with (
        _patched(session, "build_devices", build),
        _patched(session, "PoseEstimator", Exploding),
        _patched(session.plots, "write_all", lambda *a, **k: None),
    ):
        res, _, err = _capture(lambda: session.execute(cfg, "O", out))
    row = Row(name, traceback="yes" if "Traceback" in err else "no")
    if res is None:
        row.note = err.strip().splitlines()[-1] if err.strip() else "no result"
        return row
    _, run_dir, result = res
    fired = made.get("fired_ns") or made["camera"].fired_ns or made["faulty"].fired_ns
    t_ns, state = result.ticks.col("t_ns"), result.ticks.col("state")
    row.state = result.state.value
    if fired is not None and len(t_ns):
        k = int((t_ns <= fired).sum()) - 1
        running = exit_codes_state_index("RUNNING")
        after = [i for i in range(max(k, 0), len(state)) if state[i] != running]
        row.ticks_to_zero = str(after[0] - k) if after else "never"
    row.zero_confirmed = made["coils"].confirmed()
    row.rows_lost = str(result.ticks.n - _csv_rows(run_dir / "ticks.csv"))
    code = exit_codes.for_run(row.state, reason=result.reason, signal=result.signal)
    row.exit_code = str(int(code))
    row.note = _note(result.reason)
    return row


def exit_codes_state_index(name: str) -> int:
    from firmware_host.ticklog import STATE_NAMES

    return STATE_NAMES.index(name)


# ---- the serial amplifier on its pty emulator ---------------------------------------------


def _amp_driver(port: str, watchdog_ms: int = 500):
    from hal.backends.serial_amp import SerialAmpDriver, SerialAmpParams
    from hal.current_limits import CurrentLimits

    p = SerialAmpParams(port=port, watchdog_ms=watchdog_ms)
    return SerialAmpDriver(p, CurrentLimits((5.0, 5.0, 5.0), 100.0))


CMD = SinusoidSet(11.0, (2.8, 2.8, 1.0), (0.0, 1.57, 0.0))


def amp_fault(kind: str) -> Row:
    """The Safety state machine over the real serial driver, the emulator misbehaving."""
    from firmware_host.safety import Safety
    from sim_hal.amp_emulator import AmpEmulator

    row = Row(f"amp {kind}")
    events: list[str] = []

    def go() -> None:
        with AmpEmulator(idle_stop_s=10.0) as emu:
            coils = ReportingCoils(_amp_driver(emu.port))
            sf = Safety(coils, events.append)
            coils.open()
            sf.arm()
            sf.run()
            ticks = 0
            for _ in range(3):
                sf.write(CMD, 0)
            if kind == "hang":
                emu.drop_acks(1_000_000)  # executes requests, never answers
            else:
                os.write(emu._master, b"\x07\xffgarbage %% line\n")  # before the next reply
            while sf.state.value == "RUNNING" and ticks < 10:
                ticks += 1
                try:
                    sf.write(CMD, 0)
                except Exception as e:  # what the loop does with a backend error
                    sf.trip(f"coil driver error: {type(e).__name__}: {e}")
            t0 = time.perf_counter()
            while emu.snapshot().output and time.perf_counter() - t0 < 3.0:
                emu._stop.wait(0.01)
            off = not emu.snapshot().output
            row.output_off_s = f"{time.perf_counter() - t0:.2f}" if off else "still on"
            sf.stop()
            coils.close()
            row.state = sf.state.value
            row.ticks_to_zero = str(ticks) if sf.state.value != "RUNNING" else "never"
            row.zero_confirmed = coils.confirmed()
            code = exit_codes.for_run(sf.state.value, reason=sf.reason)
            row.exit_code = str(int(code))
            row.note = _note(sf.reason or "stayed RUNNING: the driver resynchronised")

    _, _, err = _capture(go)
    row.traceback = "yes" if "Traceback" in err else "no"
    if row.traceback == "yes":
        row.note = err.strip().splitlines()[-1][:80]
    return row


# ---- the log and the run folder ---------------------------------------------------------------


def _try_tmpfs(path: Path) -> bool:
    """A real 200 kB tmpfs at path when running as root and mount works."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(path)],
        capture_output=True,
        check=False,
    )
    return r.returncode == 0


def _cli(argv: list[str]) -> tuple[int | None, str, str]:
    from firmware_host.cli import main

    def call():
        try:
            return main(argv)
        except SystemExit as e:
            return e.code

    return _capture(call)  # type: ignore[return-value]


class _FullDisk:
    """Raw files that share `capacity` bytes, then fail with ENOSPC (a write that does not
    fit writes what fits, as a real file system does)."""

    def __init__(self, capacity: int) -> None:
        self.free = capacity

    def open(self, path: Path):
        disk, f = self, open(path, "wb", buffering=0)  # noqa: SIM115 (the run log closes it)

        class _File(io.RawIOBase):
            def writable(self) -> bool:
                return True

            def write(self, b) -> int:
                k = min(len(memoryview(b).cast("B")), disk.free)
                if k == 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
                disk.free -= k
                return f.write(memoryview(b).cast("B")[:k])

            def seek(self, *a) -> int:
                return f.seek(*a)

            def truncate(self, *a) -> int:
                return f.truncate(*a)

            def close(self) -> None:
                f.close()
                super().close()

        return _File()


def _set_args(sets: tuple[str, ...]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


def disk_full(config: str, out: Path, sets: tuple[str, ...] = ()) -> Row:
    from firmware_host import runlog

    where = out / "tmpfs"
    real = _try_tmpfs(where)
    row = Row("disk full", note="200 kB tmpfs" if real else "200 kB disk injected (ENOSPC)")
    # 30 s of ticks (~1 MB of CSV) cannot fit in 200 kB
    argv = ["run", "--config", config, "--path", "N", "--duration", "30", "--out", str(where)]
    argv += _set_args(sets)
    if real:
        try:
            code, out, err = _cli(argv)
        finally:
            subprocess.run(["umount", str(where)], capture_output=True, check=False)
    else:  # the run log's files on a disk that holds 200 kB in all, as the tmpfs would
        with _patched(runlog, "_open_raw", _FullDisk(200_000).open):
            code, out, err = _cli(argv)
    row.exit_code = str(code)
    row.traceback = "yes" if "Traceback" in err else "no"
    # the final line: on stderr when the log was lost, else on stdout after the summary line
    # (whose last words are "state <STATE>": the tick log keeps whole rows and the summary)
    lines = (err.strip() or out.strip()).splitlines()
    last = lines[-1] if lines else ""
    if "(state " in last:
        row.state = last.rsplit("(state ", 1)[1].rstrip(")")
    else:
        states = [ln.rsplit(", state ", 1)[1] for ln in out.splitlines() if ", state " in ln]
        row.state = states[-1] if states else "?"
    row.zero_confirmed = "NO" if "NOT CONFIRMED" in err or row.state == "NOT_ZERO" else "yes"
    row.note += f"; {last[:70]}"
    return row


def unwritable_out(config: str, out: Path, sets: tuple[str, ...] = ()) -> Row:
    target = out / "a_file"
    target.write_text("not a folder\n")
    argv = ["run", "--config", config, "--path", "O", "--out", str(target), *_set_args(sets)]
    code, _, err = _cli(argv)
    lines = err.strip().splitlines()
    return Row(
        "unwritable out",
        state="nothing started",
        exit_code=str(code),
        traceback="yes" if "Traceback" in err else "no",
        note=(lines[-1] if lines else "")[:80],
    )


# ---- subprocesses -------------------------------------------------------------------------


def _wait_for(proc: subprocess.Popen, cond: Callable[[], bool], limit_s: float) -> bool:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < limit_s:
        if cond():
            return True
        try:
            proc.wait(timeout=0.02)  # wait on the child, not a sleep: returns if it ends
            return cond()
        except subprocess.TimeoutExpired:
            pass
    return False


def double_sigint(config: str, out: Path, sets: tuple[str, ...] = ()) -> Row:
    run_out = out / "double_sigint"
    argv = [sys.executable, "-m", "firmware_host", "run", "--config", config, "--path", "O"]
    argv += ["--out", str(run_out), "--realtime", "--duration", "20", *_set_args(sets)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def running() -> bool:
        logs = list(run_out.glob("*/events.log"))
        return bool(logs) and "-> RUNNING" in logs[0].read_text()

    started = _wait_for(proc, running, 60.0)
    if started:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=0.03)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    dirs = list(run_out.glob("*"))
    kept = bool(dirs) and (dirs[0] / "summary.json").exists()
    state = "?"
    if dirs:
        ends = [ln for ln in (dirs[0] / "events.log").read_text().splitlines() if " -> " in ln]
        state = ends[-1].split(" -> ", 1)[1].split(":")[0] if ends else "?"
    rows = _csv_rows(dirs[0] / "ticks.csv") if dirs else 0
    return Row(
        "double SIGINT",
        state=state,
        exit_code=str(proc.returncode),
        traceback="yes" if "Traceback" in stderr else "no",
        zero_confirmed="NO" if state == "NOT_ZERO" or "NOT CONFIRMED" in stderr else "yes",
        note=f"summary {'kept' if kept else 'LOST'}, {rows} rows"
        + ("" if started else "; never reached RUNNING"),
    )


_DRIVER_CHILD = """
import sys
from tools.fault_campaign import CMD, _amp_driver
d = _amp_driver(sys.argv[1], int(sys.argv[2]))
d.open(); d.arm()
print("driving", flush=True)
while True:
    d.write(CMD, 0)  # every request pets the amplifier's watchdog
"""


def sigkill_emulator(watchdog_ms: int = 500) -> Row:
    from sim_hal.amp_emulator import AmpEmulator

    row = Row("SIGKILL + emulator", note=f"watchdog_ms = {watchdog_ms}; child drives the driver")
    with AmpEmulator(idle_stop_s=10.0) as emu:
        proc = subprocess.Popen(
            [sys.executable, "-c", _DRIVER_CHILD, emu.port, str(watchdog_ms)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        live = _wait_for(proc, lambda: emu.snapshot().output and emu.snapshot().requests > 20, 30)
        if not live:
            proc.kill()
            _, err = proc.communicate()
            row.note = "the child never drove the output: " + (err.strip()[-70:] or "?")
            return row
        proc.send_signal(signal.SIGKILL)
        t0 = time.perf_counter()
        proc.wait()
        while emu.snapshot().output and time.perf_counter() - t0 < 5.0 + watchdog_ms / 1e3:
            emu._stop.wait(0.005)
        off = not emu.snapshot().output
        row.output_off_s = f"{time.perf_counter() - t0:.3f}" if off else "still on"
        _, err = proc.communicate()
    row.state = "killed (no teardown)"
    row.exit_code = str(proc.returncode)
    row.traceback = "yes" if "Traceback" in err else "no"
    row.zero_confirmed = "by watchdog" if off else "NO"
    return row


# ---- a corrupt replay through the whole loop --------------------------------------------------


def _with_devices(cfg, out: Path, wrap) -> tuple[object, str, dict]:
    """session.execute with the simulated devices passed through wrap(dev, made)."""
    made: dict[str, object] = {}
    real_build = session.build_devices

    def build(c, start):
        return wrap(real_build(c, start), made)

    with (
        _patched(session, "build_devices", build),
        _patched(session.plots, "write_all", lambda *a, **k: None),
    ):
        res, _, err = _capture(lambda: session.execute(cfg, "O", out))
    return res, err, made


def corrupt_replay(config: str, out: Path, sets: tuple[str, ...] = ()) -> Row:
    """Record 1 s of the simulated camera (FFV1 + its CSV), cut the video to 60 %, replay
    it through the loop (simulated coils): the run must end at the cut, saying so."""
    from hal.backends.opencv_camera import OpenCVCamera, OpenCVCameraParams
    from hal.backends.recording import FrameRecorder, RecordingCamera

    row = Row("corrupt replay")
    stem = out / "replay" / "rec"
    stem.parent.mkdir(parents=True, exist_ok=True)
    cfg = session.resolve_config(config, [*sets, "run.duration_s=1.0", *WIDE])

    def record(dev, made):
        dev.camera = RecordingCamera(dev.camera, FrameRecorder(stem, 100.0, codec="ffv1"))
        return dev

    res, err, _ = _with_devices(cfg, out / "replay", record)
    video = stem.with_suffix(".avi")
    if res is None or not video.is_file():
        row.traceback = "yes" if "Traceback" in err else "no"
        row.note = "recording failed: " + (err.strip().splitlines() or ["?"])[-1][:60]
        return row
    data = video.read_bytes()
    video.write_bytes(data[: int(len(data) * 0.6)])

    def replay(dev, made):
        cam = OpenCVCamera(OpenCVCameraParams(source=str(video)), dev.clock)
        dev.camera = made["camera"] = cam
        dev.truth = dev.frame_truth = None  # the simulated world did not draw these frames
        dev.coils = made["coils"] = ReportingCoils(dev.coils)
        return dev

    cfg2 = session.resolve_config(config, [*sets, "run.duration_s=2.0", *WIDE])
    res, err, made = _with_devices(cfg2, out / "replay", replay)
    row.traceback = "yes" if "Traceback" in err else "no"
    if res is None:
        row.note = (err.strip().splitlines() or ["no result"])[-1][:80]
        return row
    _, run_dir, result = res
    row.state = result.state.value
    row.zero_confirmed = made["coils"].confirmed()
    row.rows_lost = str(result.ticks.n - _csv_rows(run_dir / "ticks.csv"))
    row.exit_code = str(int(exit_codes.for_run(row.state, reason=result.reason)))
    row.ticks_to_zero = "0" if "replay ended" in (result.reason or "") else "?"
    row.note = _note(result.reason)
    return row


# ---- the campaign -------------------------------------------------------------------------


def run(
    config: str, out: str | Path, *, quick: bool = False, sets: tuple[str, ...] = ()
) -> list[Row]:
    """Every fault's row (the reduced set with quick). sets: `section.key=value` overrides
    of the config for every run, before the campaign's own (its durations and limits)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sets = tuple(sets)
    rows: list[Row] = []
    for name in QUICK_SIM if quick else SIM_FAULTS:
        rows.append(sim_fault(name, config, out / "sim", sets))
    rows.append(amp_fault("garbage"))
    if not quick:
        rows.append(amp_fault("hang"))
    rows.append(disk_full(config, out, sets))
    rows.append(unwritable_out(config, out, sets))
    if not quick:
        rows.append(corrupt_replay(config, out, sets))
        rows.append(double_sigint(config, out, sets))
        rows.append(sigkill_emulator())
    from tools.campaign_ni import KINDS, ni_fault  # the NI driver on the fake task model

    rows += [ni_fault(k) for k in KINDS]
    write_table(rows, out)
    return rows


def write_table(rows: list[Row], out: Path) -> None:
    names = [f.name for f in fields(Row)]
    with open(out / "campaign.csv", "w", newline="") as f:
        w = csv.DictWriter(f, names)
        w.writeheader()
        w.writerows(asdict(r) for r in rows)
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    lines += ["| " + " | ".join(str(getattr(r, n)).replace("|", "/") for n in names) + " |"
              for r in rows]  # fmt: skip
    (out / "campaign.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.fault_campaign", description=__doc__)
    p.add_argument("--config", default="configs/sim.toml")
    p.add_argument("--out", required=True, help="folder for the runs and the table")
    p.add_argument("--quick", action="store_true", help="a reduced campaign (a few seconds)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="a config override for every run (repeatable)")  # fmt: skip
    a = p.parse_args(argv)
    rows = run(a.config, a.out, quick=a.quick, sets=tuple(a.set))
    print((Path(a.out) / "campaign.md").read_text())
    bad = [r.fault for r in rows if r.traceback == "yes" or r.silent_unconfirmed]
    if bad:
        print(f"campaign: {len(bad)} rows failed the targets: {', '.join(bad)}", file=sys.stderr)
        return int(ExitCode.FAULT)
    return int(ExitCode.COMPLETED)


if __name__ == "__main__":
    sys.exit(main())
