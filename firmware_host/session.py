"""One run from start to finish: config -> devices -> stages -> loop -> run folder."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

from firmware_host import config, exit_codes, plots, progress, summary
from firmware_host.bench_config import BenchConfig
from firmware_host.commands import CommandSource, RecordSink
from firmware_host.config import ConfigError
from firmware_host.exit_codes import ExitCode
from firmware_host.held_signals import HeldSignals, Interrupted
from firmware_host.loop import ClosedLoop, Devices, LoopResult
from firmware_host.run_options import RunOptions
from firmware_host.runlog import LogWriteError, RunDirError, RunLog, make_run_dir
from firmware_host.startup import AcquisitionFailed
from hal import CoilCalibration
from servo import PathFollower, SpeedModel, make_path
from tracker import MSFTM, PoseEstimator, find_swimmer

_NAME_OK = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,63}")


def check_run_name(name: str) -> str:
    """A run name becomes part of a folder name inside --out: letters, digits and . _ + -
    only (no '/', '..', NUL, quotes or spaces), at most 64 characters. Raises ConfigError."""
    if _NAME_OK.fullmatch(name) is None or ".." in name:
        raise ConfigError(
            f"run.name = {name!r} is not allowed (expected 1-64 of letters, digits, '.', '_', "
            "'+', '-', starting with a letter or digit, no '..')"
        )
    return name


def resolve_config(
    path: str, sets: list[str], *, duration=None, seed=None, realtime=False, name=None
) -> BenchConfig:
    """The config file, its overrides and the command line's own flags, validated once.

    Raises ConfigError (one line, every problem) for any bad input."""
    overrides = list(sets)
    if duration is not None:
        overrides.append(f"run.duration_s={duration!r}")
    if seed is not None:
        overrides.append(f"sim.seed={seed}")
    if realtime:
        overrides.append("run.realtime=true")
    if name is not None:
        overrides.append(f'run.name="{check_run_name(name)}"')
    cfg = config.load(BenchConfig, path, overrides)
    check_run_name(cfg.run.name)
    return cfg


def get_path(name: str, cfg: BenchConfig):
    try:
        p = make_path(name, scale=cfg.run.path_scale, max_radius_mm=cfg.safety.region_radius_mm)
        p.check_inside(cfg.safety.region_radius_mm)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    return p


def start_pose(cfg: BenchConfig, path) -> tuple[float, float, float]:
    """Where the simulated swimmer is put down (sim.start_offset_mm, start_offset_deg,
    start_heading_deg from the path's start); a real bench's swimmer is where it is. Raises
    ConfigError when that start is outside safety.region_radius_mm (the dish check)."""
    start = path.start_pose()
    if cfg.run.backend != "sim":
        return start
    x, y, h = cfg.sim.start_pose_on(start)
    # the whole body inside the region, as the watchdog judges the estimate
    reach_mm = math.hypot(x, y) + 0.5 * cfg.sim.swimmer.body_length_mm
    if reach_mm > cfg.safety.region_radius_mm:
        raise ConfigError(
            f"sim.start_offset_mm = {cfg.sim.start_offset_mm:g} (start_offset_deg = "
            f"{cfg.sim.start_offset_deg:g}) puts the swimmer at ({x:.1f}, {y:.1f}) mm, its "
            f"body reaching {reach_mm:.1f} mm from the dish centre: outside "
            f"safety.region_radius_mm = {cfg.safety.region_radius_mm:g} mm"
        )
    return (x, y, h)


def build_devices(cfg: BenchConfig, start_pose: tuple[float, float, float]) -> Devices:
    """The bench named by run.backend: the simulated one, or the real devices
    (firmware_host.devices.build_devices, the one factory of both)."""
    from firmware_host import devices

    return devices.build_devices(cfg, start_pose)


def make_loop(
    cfg: BenchConfig,
    devices: Devices,
    servo,
    log: RunLog,
    *,
    commands: CommandSource | None = None,
    sink: RecordSink | None = None,
    sink_records_frames: bool = False,
) -> ClosedLoop:
    """The stages of one tick, built from the config, around the given servo; with an
    operator console, its command source and record sink; with `run --record`, the
    recorder as the sink (sink_records_frames: it is handed every new frame)."""
    model = SpeedModel.from_params(cfg.servo.model)
    return ClosedLoop(
        devices=devices,
        tracker=MSFTM.from_params(cfg.tracker),
        estimator=PoseEstimator(cfg.estimator),
        servo=servo,
        acquire=_acquirer(cfg),
        coil_cal=CoilCalibration.from_params(cfg.coils),
        camera_map=cfg.camera_map,
        run_params=cfg.run,
        safety_params=cfg.safety,
        timing_params=cfg.timing,
        log=log,
        commands=commands,
        sink=sink,
        servo_params=cfg.servo,
        make_servo=lambda path: PathFollower(cfg.servo, path, model),
        sink_records_frames=sink_records_frames,
    )


def _acquirer(cfg: BenchConfig):
    """The start-up's whole-frame search, or (run.acquire = operator) none: the console's
    operator selects the swimmer, as after a failed acquisition."""
    if cfg.run.acquire == "operator":

        def leave_to_operator(image):
            raise AcquisitionFailed("acquisition left to the operator (run.acquire = operator)")

        return leave_to_operator
    return lambda image: find_swimmer(image, cfg.tracker)


class RunFolderError(ConfigError):
    """The run folder cannot be made (an unwritable --out, --out naming a file): bad input,
    nothing started."""


class LogLostError(RuntimeError):
    """The run's log could not be written (disk full ...) after the coils were zeroed; the
    summary is kept here so that it can still be printed."""

    def __init__(self, message: str, state: str, reason: str | None, signal: str | None,
                 summary: dict | None, run_dir: Path) -> None:  # fmt: skip
        super().__init__(message)
        self.state, self.reason, self.signal = state, reason, signal
        self.summary, self.run_dir = summary, run_dir


def _why(e: OSError) -> str:
    return e.strerror or str(e) or type(e).__name__


def _make_run_dir(out_root: str | Path, name: str) -> Path:
    try:
        return make_run_dir(out_root, name)
    except (RunDirError, OSError) as e:
        what = _why(e) if isinstance(e, OSError) else str(e)
        raise RunFolderError(f"cannot make a run folder in --out {out_root}: {what}") from None


def execute(
    cfg: BenchConfig,
    path_name: str,
    out_root: str | Path,
    *,
    console=None,
    options: RunOptions | None = None,
    recorder=None,
) -> tuple[dict, Path, LoopResult]:
    """Run the loop once; returns (summary, run folder, result).

    `console`, when given, is called as console(cfg, devices, run_dir, path) once the run
    folder exists and before the loop starts; it returns a started link with `.commands`
    (a CommandSource), `.sink` (a RecordSink) and `.close()`, closed after the loop has
    zeroed the coils (firmware_host.console.app). The run is otherwise the same as `run`.
    `options` (firmware_host.run_options): the tick log's formats and the progress bar.
    `recorder`, when given, is a planned firmware_host.recording.RunRecorder (`run
    --record`): opened in the run folder (its recorder process started), handed every
    frame, closed after the loop (the process joined); its figures are summary.json's
    "recording".

    Raises ConfigError (nothing started) for bad input, LogLostError when the coils were
    zeroed but the log could not be written."""
    path = get_path(path_name, cfg)
    check_replay(cfg)
    start = path.start_pose()  # the loop's hint: where the path begins
    devices = build_devices(cfg, start_pose(cfg, path))
    what = "console" if console is not None else path.name
    run_dir = _make_run_dir(out_root, f"{cfg.run.name}-{what}")
    try:
        opts = options or RunOptions()
        log = RunLog(run_dir, devices.clock.now_ns, tables=opts.tables)
        log.write_config(config.dump_toml(cfg))
        log.event(
            f"run {run_dir.name}: path {path.name}, backend {cfg.run.backend}, "
            f"seed {cfg.sim.seed}, rate {cfg.run.rate_hz} Hz"
        )
    except (LogWriteError, OSError) as e:  # nothing opened yet: the folder is not writable
        raise RunFolderError(f"cannot write in the run folder {run_dir}: {_why(e)}") from None
    follower = PathFollower(cfg.servo, path, SpeedModel.from_params(cfg.servo.model))
    link = console(cfg, devices, run_dir, path) if console is not None else None
    if link is None and recorder is not None:
        loop = make_loop(cfg, devices, follower, log, sink=recorder, sink_records_frames=True)
        try:  # the recorder process: ended and joined by recorder.close() on every path
            recorder.open(run_dir)
        except Exception as e:  # nothing opened yet but the recorder's own files
            recorder.close()
            raise RunFolderError(f"cannot record in the run folder {run_dir}: {e}") from None
    elif link is None:
        loop = make_loop(cfg, devices, follower, log)
    else:
        loop = make_loop(cfg, devices, follower, log, commands=link.commands, sink=link.sink)
    acc = summary.RunAccumulator(
        path, cfg.servo.arrival_tolerance_mm
    )  # fed by the tick log as it writes: bounded memory
    log.add_reader(acc)
    bar = progress.for_run(path, cfg.run.duration_s, enabled=opts.progress and link is None)
    if bar is not None:  # fed by the tick log too: between ticks, a few redraws a second
        log.add_reader(bar)
    # A signal after the loop gave its handlers back: held until the summary is written,
    # then it ends the run at once with the operator-stop code (firmware_host.held_signals).
    held = HeldSignals()
    with held:
        try:
            s, result = _run_and_summarise(
                cfg, loop, log, acc, path, follower, start, run_dir, recorder
            )
        except LogLostError as e:
            e.signal = e.signal or held.signal
            raise
        finally:
            if bar is not None:  # cleared before the summary line is printed
                bar.close()
            if link is not None:  # after the loop: the coils are at zero by now
                link.close()
            if recorder is not None:  # idempotent: closed already unless the loop raised
                recorder.close()
        if held.signal is None and not cfg.run.plots:
            _append_event(run_dir, "plots not drawn: run.plots = false")
        elif held.signal is None:
            try:
                held.release()
                plots.write_all(result, path, run_dir, 1e9 / result.period_ns)
                held.hold()
            except Interrupted:
                result.after_run = "while drawing the plots: summary kept, the rest not drawn"
            except (LogWriteError, OSError) as e:
                held.hold()
                raise LogLostError(
                    f"plots not written in {run_dir}: {_why(e)}",
                    result.state.value, result.reason, result.signal, s, run_dir,
                ) from None  # fmt: skip
        else:
            result.after_run = "after the run: summary kept, plots not drawn"
    if held.signal is not None:
        result.signal = result.signal or held.signal
        _append_event(run_dir, f"signal {held.signal} {result.after_run}")
    return s, run_dir, result


def _run_and_summarise(cfg, loop, log, acc, path, follower, start, run_dir, recorder=None):
    """loop.run, then the summary written (with the recording's figures: the recorder is
    closed first, after the coils are at zero); the log closed on every path."""
    s = None
    try:
        try:
            result = loop.run(heading_hint_rad=start[2])
        except (LogWriteError, OSError, KeyboardInterrupt) as e:
            # the loop zeroed the coils before its flush; zero once more, checked (safe() is
            # idempotent), so that the exit code still says whether they are confirmed zero
            sf = loop.safety
            if isinstance(e, KeyboardInterrupt):  # a second Ctrl-C in the loop's teardown
                what, sig = "interrupted again during the teardown", "SIGINT"
            else:
                what, sig = f"log write failed: {_why(e)}", getattr(loop, "_signal", None)
            sf.stop(what)
            raise LogLostError(
                f"{what} ({run_dir})", sf.state.value, sf.reason, sig, None, run_dir
            ) from None
        s = summary.compute(
            result,
            path,
            seed=cfg.sim.seed,
            rate_hz=1e9 / result.period_ns,  # with sync = camera: the camera's rate
            ideal_time_s=follower.ideal_time_s(),
            acc=acc,
            arrival_tolerance_mm=cfg.servo.arrival_tolerance_mm,
        )
        if recorder is not None:  # the queued frames written: the counts are final
            s["recording"] = recorder.close()
        try:
            log.write_summary(s)
            log.event(
                f"end: {result.state.value}" + (f" ({result.reason})" if result.reason else "")
            )
        except (LogWriteError, OSError) as e:
            raise LogLostError(
                f"summary not written in {run_dir}: {_why(e)}",
                result.state.value, result.reason, result.signal, s, run_dir,
            ) from None  # fmt: skip
    finally:
        try:
            log.close()
        except OSError:
            pass
    return s, result


def _append_event(run_dir: Path, line: str) -> None:
    """One line at the end of events.log after the run log is closed (as plots do)."""
    try:
        with open(run_dir / "events.log", "a") as f:
            f.write(line + "\n")
    except OSError:
        pass


def check_replay(cfg: BenchConfig) -> None:
    """A replayed video must exist before any device is opened (bad input, exit 2)."""
    if cfg.run.backend != "bench" or cfg.camera.backend != "opencv":
        return
    from hal.backends.opencv_camera import OpenCVUnavailable, is_device, probe_video

    src = cfg.camera.opencv.source
    if is_device(src):
        return
    p = Path(src)
    if not p.is_file():
        what = "is a directory" if p.is_dir() else "not found"
        raise ConfigError(f"camera.opencv.source: replay video {what}: {p}")
    try:
        wrong = probe_video(cfg.camera.opencv)
    except OpenCVUnavailable as e:
        raise ConfigError(str(e)) from None
    if wrong is not None:
        raise ConfigError(wrong)


def _stop_why(run_dir: Path) -> str | None:
    """Why a run was STOPPED, as events.log says ('path completed', 'duration 5.0 s ...')."""
    try:
        lines = (run_dir / "events.log").read_text().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        if "-> STOPPED: " in line:
            return line.split("-> STOPPED: ", 1)[1]
    return None


def run_from_args(args) -> int:
    """`run`: the whole run from the command line; returns its exit code
    (firmware_host.exit_codes) after printing the summary and the final line."""
    from firmware_host.run_options import overrides, run_options

    opts = run_options(args)  # --format parquet without pyarrow: bad input, nothing started
    sets = list(args.set) + overrides(args)  # --path-scale
    if args.calibration:
        from firmware_host.calibration import calibration_overrides, read_calibration

        # the bench's own swim model replaces [servo.model]; a later --set still wins
        sets = calibration_overrides(read_calibration(args.calibration)) + sets
    cfg = resolve_config(
        args.config,
        sets,
        duration=args.duration,
        seed=args.seed,
        realtime=args.realtime,
        name=args.name,
    )
    get_path(args.path, cfg)  # refuse a bad path before anything starts
    if cfg.run.acquire == "operator":
        raise ConfigError(
            "run.acquire = 'operator' needs an operator: use python -m firmware_host console "
            "(a plain run finds the swimmer itself: run.acquire = 'auto')"
        )
    recorder = None
    if getattr(args, "record_fps", None) is not None and not args.record:
        raise ConfigError("--record-fps needs --record raw|overlay")
    if getattr(args, "record", None):
        from firmware_host.recording import RunRecorder

        recorder = RunRecorder(args.record, cfg, get_path(args.path, cfg), args.record_fps)
        print(recorder.plan(args.out))  # the size a minute; refused (exit 2) if it cannot fit
    return execute_and_report(cfg, args.path, args.out, options=opts, recorder=recorder)


def execute_and_report(
    cfg: BenchConfig,
    path_name: str,
    out_root,
    *,
    console=None,
    options: RunOptions | None = None,
    recorder=None,
) -> int:
    """execute(), then the summary line, the run folder and the final line in words;
    returns the exit code (firmware_host.exit_codes). `run` and `console` both end here."""
    try:
        s, run_dir, result = execute(
            cfg, path_name, out_root, console=console, options=options, recorder=recorder
        )
    except LogLostError as e:
        if e.summary is not None:  # what could not be written is printed
            print(summary.one_line(e.summary))
        code = exit_codes.for_run(e.state, reason=e.reason, signal=e.signal)
        if code is ExitCode.COMPLETED:
            code = ExitCode.FAULT  # the run's record is incomplete: not a clean end
        print(f"run folder: {e.run_dir} (incomplete)")
        print(exit_codes.final_line(code, f"{e} (state {e.state})"), file=sys.stderr)
        return int(code)
    print(summary.one_line(s))
    if s.get("recording") is not None:
        from firmware_host.recording import summary_line

        print(summary_line(s["recording"]))
    print(f"run folder: {run_dir}")
    code = exit_codes.for_run(result.state.value, reason=result.reason, signal=result.signal)
    detail = result.reason or _stop_why(run_dir) or result.state.value
    if result.after_run:  # a signal after the loop (the coils were zeroed by then)
        detail = f"signal {result.signal} {result.after_run} (run {detail})"
    line = exit_codes.final_line(code, detail)
    print(line, file=sys.stderr if code is ExitCode.NOT_ZERO else sys.stdout)
    return int(code)
