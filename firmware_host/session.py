"""One run from start to finish: config -> devices -> stages -> loop -> run folder."""

from __future__ import annotations

from pathlib import Path

from firmware_host import config, plots, summary
from firmware_host.bench_config import BenchConfig
from firmware_host.commands import CommandSource, RecordSink
from firmware_host.config import ConfigError
from firmware_host.loop import ClosedLoop, Devices, LoopResult
from firmware_host.runlog import RunLog, make_run_dir
from hal import CoilCalibration
from servo import PathFollower, SpeedModel, make_path
from tracker import MSFTM, PoseEstimator, find_swimmer


def resolve_config(
    path: str, sets: list[str], *, duration=None, seed=None, realtime=False, name=None
) -> BenchConfig:
    overrides = list(sets)
    if duration is not None:
        overrides.append(f"run.duration_s={duration}")
    if seed is not None:
        overrides.append(f"sim.seed={seed}")
    if realtime:
        overrides.append("run.realtime=true")
    if name is not None:
        overrides.append(f'run.name="{name}"')
    return config.load(BenchConfig, path, overrides)


def get_path(name: str, cfg: BenchConfig):
    try:
        p = make_path(name)
        p.check_inside(cfg.safety.region_radius_mm)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    return p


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
) -> ClosedLoop:
    """The stages of one tick, built from the config, around the given servo; with an
    operator console, its command source and record sink."""
    model = SpeedModel.from_params(cfg.servo.model)
    return ClosedLoop(
        devices=devices,
        tracker=MSFTM.from_params(cfg.tracker),
        estimator=PoseEstimator(cfg.estimator),
        servo=servo,
        acquire=lambda image: find_swimmer(image, cfg.tracker),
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
    )


def execute(
    cfg: BenchConfig, path_name: str, out_root: str | Path
) -> tuple[dict, Path, LoopResult]:
    """Run the loop once; returns (summary, run folder, result)."""
    path = get_path(path_name, cfg)
    start = path.start_pose()
    devices = build_devices(cfg, start)
    run_dir = make_run_dir(out_root, f"{cfg.run.name}-{path.name}")
    log = RunLog(run_dir, devices.clock.now_ns)
    log.write_config(config.dump_toml(cfg))
    log.event(
        f"run {run_dir.name}: path {path.name}, backend {cfg.run.backend}, "
        f"seed {cfg.sim.seed}, rate {cfg.run.rate_hz} Hz"
    )
    follower = PathFollower(cfg.servo, path, SpeedModel.from_params(cfg.servo.model))
    loop = make_loop(cfg, devices, follower, log)
    try:
        result = loop.run(heading_hint_rad=start[2])
        s = summary.compute(
            result,
            path,
            seed=cfg.sim.seed,
            rate_hz=1e9 / result.period_ns,  # with sync = camera: the camera's rate
            ideal_time_s=follower.ideal_time_s(),
        )
        log.write_summary(s)
        log.event(f"end: {result.state.value}" + (f" ({result.reason})" if result.reason else ""))
    finally:
        log.close()
    plots.write_all(result, path, run_dir, 1e9 / result.period_ns)
    return s, run_dir, result


def run_from_args(args) -> int:
    sets = list(args.set)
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
    s, run_dir, result = execute(cfg, args.path, args.out)
    print(summary.one_line(s))
    print(f"run folder: {run_dir}")
    if result.state.value == "SAFE":
        print(f"ended SAFE: {result.reason}")
        return 1
    return 0
