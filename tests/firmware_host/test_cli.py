"""Bad input: one line naming it, exit 2, nothing started (no run folder)."""

from __future__ import annotations

import pytest

from firmware_host.cli import main
from tests.firmware_host.small_frames import SMALL_FRAMES

CFG = "configs/sim.toml"
SMALL = [a for s in SMALL_FRAMES for a in ("--set", s)]  # 640 x 512 at the same 10 px/mm


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--path", "Q"], ["unknown path 'Q'", "O", "N"]),
        (["--path", "O", "--set", "sim.swimmer.sped_gain=1"], ["sim.swimmer.sped_gain"]),
        (["--path", "O", "--set", "run.rate_hz=1000"], ["run.rate_hz = 1000", "[20.0, 200.0]"]),
        (["--path", "O", "--config", "configs/nope.toml"], ["config file not found"]),
        (["--path", "O", "--set", "servo.b_min_gauss=70"], ["servo", "b_min"]),
        (["--path", "O", "--calibration", "nope.toml"], ["calibration file not found"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2_with_nothing_started(tmp_path, capsys, argv, words):
    out = tmp_path / "runs"
    base = ["run", "--config", "configs/sim.toml", "--out", str(out)]
    if "--config" in argv:
        base = ["run", "--out", str(out)]
    assert main(base + argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    for w in words:
        assert w in err
    assert not out.exists()


def test_missing_required_argument_is_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "--path", "O"])
    assert e.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_params_lists_every_key_with_unit_and_range(capsys):
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    assert "sim.swimmer.speed_gain = 0.75" in out
    assert "run.rate_hz = 100.0  (float in [20.0, 200.0] Hz)" in out


# ---- bad input of issue 11 section 5: one line, exit 2, no run folder, no device opened ----


def _bad(tmp_path, capsys, argv, monkeypatch=None):
    out = tmp_path / "runs"
    opened = []
    if monkeypatch is not None:  # any device built or opened would be a bug: record it
        from firmware_host import session

        monkeypatch.setattr(session, "build_devices", lambda *a: opened.append(a))
    code = main(["run", "--out", str(out), *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert not out.exists() and opened == []
    return err


def test_a_config_that_is_not_utf8_is_named_with_its_line(tmp_path, capsys, monkeypatch):
    f = tmp_path / "latin1.toml"
    f.write_bytes(b'[run]\nname = "caf\xe9"\n')
    err = _bad(tmp_path, capsys, ["--config", str(f), "--path", "O"], monkeypatch)
    assert "not UTF-8" in err and "line 2" in err and "0xe9" in err


def test_a_directory_as_the_config_is_not_called_missing(tmp_path, capsys, monkeypatch):
    err = _bad(tmp_path, capsys, ["--config", str(tmp_path), "--path", "O"], monkeypatch)
    assert "is a directory" in err and "not found" not in err


def test_a_set_value_with_a_newline_is_refused_not_dropped(tmp_path, capsys, monkeypatch):
    argv = ["--config", CFG, "--path", "O", "--set", "sim.seed=3\nrun.rate_hz=1000"]
    err = _bad(tmp_path, capsys, argv, monkeypatch)
    assert "newline" in err and "--set" in err


def test_every_bad_key_is_reported_with_did_you_mean(tmp_path, capsys, monkeypatch):
    sets = ["run.rate_hzz=50", "sim.swimmer.sped_gain=1", "run.duration_s=-4", "run.zzzz=1"]
    argv = ["--config", CFG, "--path", "O"] + [a for s in sets for a in ("--set", s)]
    err = _bad(tmp_path, capsys, argv, monkeypatch)
    assert "4 problems" in err
    assert "run.rate_hzz (did you mean rate_hz?)" in err
    assert "sim.swimmer.sped_gain (did you mean speed_gain?)" in err
    assert "run.duration_s = -4" in err
    assert "run.zzzz (known in this table:" in err


@pytest.mark.parametrize("name", ["../../x", "a/b", "..", "a\x00b", 'q"uote', "it's", ""])
def test_a_run_name_that_could_leave_out_is_refused(tmp_path, capsys, monkeypatch, name):
    err = _bad(tmp_path, capsys, ["--config", CFG, "--path", "O", "--name", name], monkeypatch)
    assert "run.name" in err and "not allowed" in err
    assert not (tmp_path / "x").exists()


def test_a_run_name_in_the_config_file_is_checked_too(tmp_path, capsys, monkeypatch):
    f = tmp_path / "c.toml"
    f.write_text('[run]\nname = "../escape"\n')
    err = _bad(tmp_path, capsys, ["--config", str(f), "--path", "O"], monkeypatch)
    assert "run.name = '../escape' is not allowed" in err


@pytest.mark.parametrize(
    "value, words",
    [("1e999", ["run.duration_s = inf", "not a finite number"]), ("1e300", ["1e+300"])],
)
def test_huge_numbers_are_reported_readably(tmp_path, capsys, monkeypatch, value, words):
    argv = ["--config", CFG, "--path", "O", "--set", f"run.duration_s={value}"]
    err = _bad(tmp_path, capsys, argv, monkeypatch)
    for w in words:
        assert w in err


@pytest.mark.parametrize(
    "body, words",
    [
        # 2000 loops across the whole drawing: ~500 points each at 0.25 mm, 10^6 in all
        (
            '<path d="M 0 0' + " C 0 100 100 100 100 0 C 100 -100 0 -100 0 0" * 1000 + '"/>',
            ["flattens to more than 200000 points"],
        ),
        ('<path d="M 0 0 L 1e300 0 L 1e300 1"/>', ["coordinate 1e+300", "beyond"]),
        ('<path d="M 0 0 L 1e999 0 L 1 1"/>', ["coordinate inf", "beyond"]),
    ],
)
def test_svg_that_would_flatten_to_millions_or_has_huge_numbers_is_one_line(
    tmp_path, capsys, monkeypatch, body, words
):
    f = tmp_path / "bad.svg"
    f.write_text(f'<svg xmlns="http://www.w3.org/2000/svg">{body}</svg>')
    err = _bad(tmp_path, capsys, ["--config", CFG, "--path", str(f)], monkeypatch)
    for w in words:
        assert w in err


def test_a_csv_with_too_many_points_says_the_cap(tmp_path, capsys, monkeypatch):
    from servo.path_files import MAX_PATH_POINTS

    f = tmp_path / "many.csv"
    f.write_text("".join(f"{i * 1e-4:.4f},0\n" for i in range(MAX_PATH_POINTS + 5)))
    err = _bad(tmp_path, capsys, ["--config", CFG, "--path", str(f)], monkeypatch)
    assert f"more than {MAX_PATH_POINTS} points" in err


def test_an_unwritable_out_is_one_line_and_exit_2(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("not a folder")
    code = main(["run", "--config", CFG, "--path", "O", "--out", str(target)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "cannot make a run folder" in err


# ---- exit codes: one table, the same everywhere --------------------------------------------


def test_the_readme_shows_the_exit_code_table_of_the_code():
    from firmware_host.exit_codes import table_markdown

    assert table_markdown() in open("README.md").read()


def _run_cli(tmp_path, capsys, monkeypatch, fault: str):
    """A short simulated run through main(), with one fault wrapped around the devices."""
    import signal

    from firmware_host import session
    from hal import ZeroReport
    from sim_hal.coil_driver import SimCoilDriver
    from sim_hal.faults import FaultyCamera, FaultyCoils, Trigger

    real_build = session.build_devices

    def build(cfg, start):
        dev = real_build(cfg, start)
        trig = Trigger(dev.clock, after_start_ns=200_000_000)
        kind = "signal" if fault == "SIGINT" else "none"
        dev.camera = FaultyCamera(dev.camera, trig, kind, signum=signal.SIGINT)
        dev.coils = FaultyCoils(dev.coils, trig, fail=fault in ("coil error", "not zero"))
        return dev

    if fault == "not zero":  # the amplifier stopped answering: its zero is never confirmed
        monkeypatch.setattr(
            SimCoilDriver, "safe", lambda self: ZeroReport(False, "no reply to OUT 0")
        )
    monkeypatch.setattr(session, "build_devices", build)
    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
    argv = ["run", "--config", CFG, "--path", "O", "--out", str(tmp_path), "--duration", "0.5"]
    code = main(argv + SMALL)  # the outcome is not about frames
    cap = capsys.readouterr()
    return code, cap.out.strip().splitlines(), cap.err.strip().splitlines()


@pytest.mark.parametrize(
    "fault, code, words",
    [
        ("none", 0, "exit 0: completed: duration 0.5 s reached"),
        ("coil error", 1, "exit 1: fault (SAFE, coils at zero): coil driver error: OSError"),
        ("SIGINT", 3, "exit 3: operator stop (coils at zero): signal SIGINT"),
        ("not zero", 4, "exit 4: COILS NOT CONFIRMED ZERO: check the bench: no reply to OUT 0"),
    ],
)
def test_each_outcome_has_its_exit_code_and_a_final_line_in_words(
    tmp_path, capsys, monkeypatch, fault, code, words
):
    got, out, err = _run_cli(tmp_path, capsys, monkeypatch, fault)
    assert got == code
    last = (err if code == 4 else out)[-1]
    assert last.startswith(words), last
    assert not any("Traceback" in line for line in err)
    (run_dir,) = tmp_path.iterdir()
    events = (run_dir / "events.log").read_text()
    if code == 4:
        assert "COILS NOT CONFIRMED ZERO" in events and "-> NOT_ZERO" in events
        assert "(after coil driver error: OSError" in last  # what led to it is kept
    else:
        assert "NOT_ZERO" not in events


@pytest.mark.parametrize("what", ["missing", "wrong size"])
def test_a_bad_replay_video_fails_before_any_device_is_opened(tmp_path, capsys, monkeypatch, what):
    import cv2
    import numpy as np

    video = tmp_path / "rec.avi"
    if what == "wrong size":
        w = cv2.VideoWriter(
            str(video), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"Y800"), 25.0, (64, 48), False
        )
        w.write(np.zeros((48, 64), np.uint8))
        w.release()
    sets = ["camera.backend=opencv", f'camera.opencv.source="{video}"']
    sets += ["camera.opencv.width_px=1280", "camera.opencv.height_px=1024"]
    argv = ["--config", "configs/bench.example.toml", "--path", "O"]
    argv += [a for s in sets for a in ("--set", s)]
    err = _bad(tmp_path, capsys, argv, monkeypatch)
    assert ("replay video not found" if what == "missing" else "is 64 x 48 px") in err


@pytest.mark.parametrize(
    "state, reason, signal, code",
    [
        ("STOPPED", None, None, 0),
        ("SAFE", "camera timeout", None, 1),
        ("SAFE", "signal SIGINT", "SIGINT", 3),
        ("SAFE", "operator e-stop", None, 3),
        ("NOT_ZERO", "COILS NOT CONFIRMED ZERO: x (after signal SIGTERM)", "SIGTERM", 4),
        ("NOT_ZERO", "COILS NOT CONFIRMED ZERO: x", None, 4),
    ],
)
def test_not_zero_takes_precedence_then_an_operator_stop_then_a_fault(state, reason, signal, code):
    from firmware_host.exit_codes import for_run

    assert for_run(state, reason=reason, signal=signal) == code


def test_run_refuses_operator_acquisition_without_a_console(tmp_path, capsys):
    from firmware_host import cli

    code = cli.main(["run", "--config", "configs/sim.toml", "--path", "O", "--out",
                     str(tmp_path), "--set", "run.acquire=operator"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "needs an operator" in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())  # nothing started


def test_a_camera_whose_latency_is_over_the_stale_limit_is_named_at_start_up(
    tmp_path, capsys, monkeypatch
):
    # 3 frames of latency at 50 fps: every frame is 60 ms old on arrival, over the 50 ms
    # limit, so start-up never gets a fresh one (found by sweeps/robustness.toml); the final
    # line must say so and what to change, not only "fewer than 6 fresh frames"
    from firmware_host import session

    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
    sets = ["--set", "sim.camera.fps=50", "--set", "sim.camera.latency_frames=3", *SMALL]
    argv = ["run", "--config", CFG, "--path", "O", "--out", str(tmp_path), "--duration", "3"]
    assert main(argv + sets) == 1
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("exit 1: fault (SAFE, coils at zero): start-up failed: fewer than 6")
    assert "0 fresh; median age on arrival 60.0 ms against safety.stale_frame_s = 50.0 ms" in last
    assert last.endswith("raise safety.stale_frame_s)")
