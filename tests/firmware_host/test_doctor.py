"""The device doctor: what it says with drivers, runtimes and devices present or missing."""

from __future__ import annotations

import os
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import pytest

from firmware_host import doctor as doc
from firmware_host.doctor import FAIL, INFO, MISSING, OK, WARN, doctor
from sim_hal import VirtualClock
from tests.hal.backends import fake_vmbpy

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "configs" / "bench.example.toml"


def _statuses(rep, area, name=None):
    return [c.status for c in rep.find(area, name)]


def _details(rep, area, name=None):
    return " | ".join(c.detail for c in rep.find(area, name))


def _bench(tmp_path, coil="nidaq", camera="vimba", extra=""):
    p = tmp_path / "bench.toml"
    p.write_text(
        f'[run]\nbackend = "bench"\n[coil_driver]\nbackend = "{coil}"\n'
        f'[camera]\nbackend = "{camera}"\n{extra}'
    )
    return p


class _Dev:
    """A pyusb device: ids, bus address and (for USBTMC) its interface classes."""

    def __init__(self, vid, pid, bus=1, addr=4, usbtmc=False):
        self.idVendor, self.idProduct, self.bus, self.address = vid, pid, bus, addr
        cls = (0xFE, 0x03) if usbtmc else (0xFF, 0x00)
        intf = types.SimpleNamespace(bInterfaceClass=cls[0], bInterfaceSubClass=cls[1])
        self._cfgs = [[intf]]

    def __iter__(self):
        return iter(self._cfgs)


@pytest.fixture
def fake_usb(monkeypatch):
    devices = []

    def find(find_all=False, custom_match=None):
        return [d for d in devices if custom_match is None or custom_match(d)]

    core = types.ModuleType("usb.core")
    core.find = find
    usb = types.ModuleType("usb")
    usb.core, usb.__version__ = core, "fake"
    monkeypatch.setitem(sys.modules, "usb", usb)
    monkeypatch.setitem(sys.modules, "usb.core", core)
    return devices


@pytest.fixture
def no_vmbpy(monkeypatch):
    monkeypatch.setitem(sys.modules, "vmbpy", None)


def test_sim_config_needs_no_hardware(no_vmbpy):
    rep = doctor(ROOT / "configs" / "sim.toml")
    assert rep.ok and "simulated bench" in rep.summary
    assert _statuses(rep, "config") == [OK]
    assert _statuses(rep, "driver", "vmbpy") == [INFO]  # not needed, so not a problem
    assert rep.text().endswith("everything this config needs is here")


def test_bench_example_tables_are_valid_for_their_backends():
    rep = doctor(EXAMPLE, clock=VirtualClock(), camera_wait_s=0.0)
    tables = {c.name: c.status for c in rep.find("config") if c.name}
    assert tables == {n: OK for n in ("[nidaq]", "[serial_amp]", "[generator]", "[usbtmc]",
                                      "[camera.vimba]", "[camera.opencv]")}  # fmt: skip


def test_missing_driver_and_runtime_are_said_in_plain_words(tmp_path, no_vmbpy, monkeypatch):
    nidaqmx = types.ModuleType("nidaqmx")
    system = types.ModuleType("nidaqmx.system")

    class DaqNotFoundError(Exception):
        pass

    def local():
        raise DaqNotFoundError("Could not find an installation of NI-DAQmx.")

    system.System = types.SimpleNamespace(local=local)
    nidaqmx.system, nidaqmx.__version__ = system, "1.7.0"
    monkeypatch.setitem(sys.modules, "nidaqmx", nidaqmx)
    monkeypatch.setitem(sys.modules, "nidaqmx.system", system)
    rep = doctor(_bench(tmp_path), clock=VirtualClock())
    assert not rep.ok
    assert _statuses(rep, "driver", "vmbpy") == [MISSING]
    assert "pip install vmbpy" in _details(rep, "driver", "vmbpy")
    assert _statuses(rep, "coil driver", "nidaq") == [MISSING]
    assert "NI-DAQmx runtime is not installed" in _details(rep, "coil driver", "nidaq")
    assert _statuses(rep, "camera", "vimba") == [MISSING]
    assert "MISSING  driver vmbpy" in rep.text() and "problems" in rep.text()


def _fake_daq(monkeypatch, devices: dict[str, list[str]]):
    ver = types.SimpleNamespace(major_version=2025, minor_version=1)
    devs = [
        types.SimpleNamespace(
            name=n, product_type="NI 9263",
            ao_physical_chans=types.SimpleNamespace(channel_names=chans),
            ai_physical_chans=types.SimpleNamespace(channel_names=[]),
        )
        for n, chans in devices.items()
    ]  # fmt: skip
    system = types.ModuleType("nidaqmx.system")
    system.System = types.SimpleNamespace(
        local=lambda: types.SimpleNamespace(driver_version=ver, devices=devs)
    )
    nidaqmx = types.ModuleType("nidaqmx")
    nidaqmx.system, nidaqmx.__version__ = system, "1.7.0"
    monkeypatch.setitem(sys.modules, "nidaqmx", nidaqmx)
    monkeypatch.setitem(sys.modules, "nidaqmx.system", system)


def test_nidaq_channels_are_looked_up_on_the_devices_seen(tmp_path, monkeypatch, no_vmbpy):
    _fake_daq(monkeypatch, {"cDAQ1Mod1": [f"cDAQ1Mod1/ao{k}" for k in range(4)]})
    cfg = _bench(tmp_path, extra='[nidaq]\nao_y = "cDAQ1Mod1/ao7"\nao_z = "cDAQ1Mod3/ao0"\n')
    rep = doctor(cfg, clock=VirtualClock())
    d = rep.find("coil driver", "nidaq")
    assert d[0].status == OK and "NI-DAQmx 2025.1" in d[0].detail
    assert "cDAQ1Mod1 (NI 9263)" in d[1].detail
    lines = {c.detail.split(" ")[0]: c for c in d[2:]}
    assert lines["nidaq.ao_x"].status == OK
    assert lines["nidaq.ao_y"].status == FAIL and "cDAQ1Mod1/ao3" in lines["nidaq.ao_y"].detail
    assert lines["nidaq.ao_z"].status == FAIL and "no NI device 'cDAQ1Mod3'" in (
        lines["nidaq.ao_z"].detail
    )


def test_vimba_camera_is_opened_until_its_first_frame(tmp_path, monkeypatch, fake_usb):
    cam = fake_vmbpy.FakeCamera()
    cam.on_start = lambda c: c.emit(np.zeros((1024, 1280), np.uint8), 0, 0)
    monkeypatch.setitem(sys.modules, "vmbpy", fake_vmbpy.make_module([cam]))
    fake_usb += [_Dev(0x1AB2, 0x0001, 2, 3), _Dev(0x3923, 0x7A71, 2, 5)]
    rep = doctor(_bench(tmp_path), clock=VirtualClock())
    c = rep.find("camera", "vimba")
    assert [x.status for x in c] == [OK, OK]
    assert "Mako U-130B DEV_000F315C0001 opened" in c[0].detail
    assert c[1].detail.endswith("1280 x 1024 Mono8")
    assert cam.inside == 0 and cam.stopped == 1  # closed again
    usb = _details(rep, "usb")
    assert "002:003 1ab2:0001 Allied Vision" in usb and "3923:7a71 National Instruments" in usb


def test_a_camera_that_sends_nothing_fails_after_the_wait(tmp_path, monkeypatch):
    cam = fake_vmbpy.FakeCamera()
    monkeypatch.setitem(sys.modules, "vmbpy", fake_vmbpy.make_module([cam]))
    clock = VirtualClock()
    rep = doctor(_bench(tmp_path), clock=clock, camera_wait_s=0.5)
    c = rep.find("camera", "vimba")
    assert c[-1].status == FAIL and "no frame within 0.5 s" in c[-1].detail
    assert clock.now_ns() >= 500_000_000


def test_opencv_recording_is_checked_by_reading_a_frame(tmp_path, no_vmbpy):
    clip = tmp_path / "rec.avi"
    w = cv2.VideoWriter(str(clip), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"Y800"), 50.0,
                        (64, 48), False)  # fmt: skip
    w.write(np.zeros((48, 64), np.uint8))
    w.release()
    cfg = _bench(tmp_path, camera="opencv", extra=f'[camera.opencv]\nsource = "{clip}"\n')
    rep = doctor(cfg, clock=VirtualClock())
    assert _statuses(rep, "camera", "opencv") == [OK, OK]
    assert "64 x 48 Mono8" in _details(rep, "camera", "opencv")
    assert _statuses(rep, "driver", "vmbpy") == [INFO]  # this bench does not need it


def test_serial_port_is_opened_without_touching_the_outputs(tmp_path, no_vmbpy):
    master, slave = os.openpty()
    try:
        port = os.ttyname(slave)
        rep = doctor(_bench(tmp_path, "serial_amp", "opencv",
                            f'[serial_amp]\nport = "{port}"\n'), clock=VirtualClock())  # fmt: skip
        s = rep.find("coil driver", "serial_amp")
        assert s[-1].status == OK and f"{port!r} opens at 115200 baud" in s[-1].detail
        os.set_blocking(master, False)
        with pytest.raises(BlockingIOError):  # nothing was sent to the amplifier
            os.read(master, 64)
    finally:
        os.close(master)
        os.close(slave)
    rep = doctor(_bench(tmp_path, "serial_amp", "opencv", '[serial_amp]\nport = "/dev/nope"\n'))
    s = rep.find("coil driver", "serial_amp")
    assert s[-1].status == FAIL and "'/dev/nope' does not open" in s[-1].detail


def test_usbtmc_generator_is_found_by_its_ids(tmp_path, fake_usb, no_vmbpy):
    fake_usb += [_Dev(0x0957, 0x2C07, usbtmc=True), _Dev(0x1AB1, 0x0642, usbtmc=True)]
    cfg = _bench(tmp_path, "generator", "opencv", "[usbtmc]\nvendor_id = 0x1AB1\n")
    c = doctor(cfg, clock=VirtualClock()).find("coil driver", "generator")
    assert c[0].status == OK and "1ab1:0642 Rigol" in c[0].detail
    cfg = _bench(tmp_path, "generator", "opencv", "[usbtmc]\nvendor_id = 0x0699\n")
    c = doctor(cfg, clock=VirtualClock()).find("coil driver", "generator")
    assert c[0].status == FAIL and "2 USBTMC device(s) seen" in c[0].detail


def test_unknown_backend_and_bad_table_are_config_failures(tmp_path, no_vmbpy):
    cfg = _bench(tmp_path, coil="laser", extra="[camera.vimba]\nexposure_us = -1.0\n")
    rep = doctor(cfg, clock=VirtualClock())
    bad = {c.name: c.detail for c in rep.find("config") if c.status == FAIL}
    assert "one of nidaq, serial_amp, generator" in bad["coil_driver.backend"]
    assert "camera.vimba.exposure_us = -1.0" in bad["[camera.vimba]"]


def test_cli_exit_codes(tmp_path, capsys, no_vmbpy):
    assert doc.main(["--config", str(ROOT / "configs" / "sim.toml")]) == 0
    assert doc.main(["--config", str(tmp_path / "none.toml")]) == 2
    assert "config file not found" in capsys.readouterr().out
    (tmp_path / "bad.toml").write_text("[run\n")
    assert doc.main(["--config", str(tmp_path / "bad.toml")]) == 2
    cfg = _bench(tmp_path, camera="opencv", extra='[camera.opencv]\nsource = "/nope.avi"\n')
    assert doc.main(["--config", str(cfg)]) == 1


# ---- protections: what zeroes the coils if the PC dies (issue 11) ---------------------------
def _protections(rep):
    return rep.find("coil driver", "protections")


def test_a_bench_with_the_amplifier_watchdog_off_is_refused_unless_named(tmp_path, no_vmbpy):
    from firmware_host import config
    from firmware_host.bench_config import BenchConfig

    cfg = _bench(tmp_path, "serial_amp", "opencv", "[serial_amp]\nwatchdog_ms = 0\n")
    with pytest.raises(config.ConfigError, match="serial_amp.allow_no_watchdog = true"):
        config.load(BenchConfig, cfg)
    rep = doctor(cfg, clock=VirtualClock(), camera_wait_s=0.0)
    assert "serial_amp.watchdog_ms = 0 leaves the coils on" in _details(rep, "config")
    (p,) = _protections(rep)
    assert p.status == WARN and p.detail.startswith("protections: none: serial_amp.watchdog_ms")
    named = "[serial_amp]\nwatchdog_ms = 0\nallow_no_watchdog = true\n"
    cfg = _bench(tmp_path, "serial_amp", "opencv", named)
    assert config.load(BenchConfig, cfg).serial_amp.allow_no_watchdog
    (p,) = _protections(doctor(cfg, clock=VirtualClock(), camera_wait_s=0.0))
    assert p.status == WARN  # accepted, still warned


def test_the_simulated_bench_may_run_without_an_amplifier_watchdog(tmp_path):
    from firmware_host import config
    from firmware_host.bench_config import BenchConfig

    p = tmp_path / "sim.toml"
    p.write_text('[coil_driver]\nbackend = "serial_amp"\n[serial_amp]\nwatchdog_ms = 0\n')
    assert config.load(BenchConfig, p).serial_amp.watchdog_ms == 0


def test_serial_amp_watchdog_is_reported_as_its_protection(tmp_path, no_vmbpy):
    rep = doctor(_bench(tmp_path, "serial_amp", "opencv"), clock=VirtualClock(), camera_wait_s=0)
    (p,) = _protections(rep)
    assert (p.status, p.detail) == (OK, "protections: amplifier watchdog 500 ms: yes")


def test_the_generator_is_said_to_have_no_dead_man(tmp_path, fake_usb, no_vmbpy):
    rep = doctor(_bench(tmp_path, "generator", "opencv"), clock=VirtualClock(), camera_wait_s=0)
    (p,) = _protections(rep)
    assert p.status == WARN and "has no dead-man; if the PC dies its outputs stay on" in p.detail


def _real_nidaqmx_seeing(monkeypatch, chans):
    """nidaqmx's real layer over the mocked interpreter; the system sees one AO module."""
    import nidaqmx.system

    ver = types.SimpleNamespace(major_version=2025, minor_version=1)
    dev = types.SimpleNamespace(
        name="cDAQ1Mod1",
        product_type="NI 9263",
        ao_physical_chans=types.SimpleNamespace(channel_names=chans),
        ai_physical_chans=types.SimpleNamespace(channel_names=[]),
    )
    local = types.SimpleNamespace(driver_version=ver, devices=[dev])
    monkeypatch.setattr(nidaqmx.system.System, "local", staticmethod(lambda: local))


def test_nidaq_protections_are_asked_of_the_hardware(tmp_path, monkeypatch, no_vmbpy):
    from tests.hal.backends.mock_interpreter import mocked_daqmx

    _real_nidaqmx_seeing(monkeypatch, [f"cDAQ1Mod1/ao{k}" for k in range(4)])
    with mocked_daqmx() as daq:
        rep = doctor(_bench(tmp_path, camera="opencv"), clock=VirtualClock(), camera_wait_s=0)
        daq.interp.start_task.assert_not_called()  # nothing was made live
        daq.interp.control_watchdog_task.assert_not_called()
    (p,) = _protections(rep)
    assert (p.status, p.detail) == (
        OK,
        "protections: AO idle 0 V: yes; chassis watchdog 100 ms: yes",
    )


def test_nidaq_without_either_protection_says_so_plainly(tmp_path, monkeypatch, no_vmbpy):
    from nidaqmx.errors import DaqError

    from tests.hal.backends.mock_interpreter import mocked_daqmx

    _real_nidaqmx_seeing(monkeypatch, [f"cDAQ1Mod1/ao{k}" for k in range(4)])
    with mocked_daqmx() as daq:
        daq.interp.set_chan_attribute_int32.side_effect = DaqError("not supported", -200452)
        daq.interp.create_watchdog_timer_task_ex.side_effect = DaqError("no watchdog", -200220)
        rep = doctor(_bench(tmp_path, camera="opencv"), clock=VirtualClock(), camera_wait_s=0)
    (p,) = _protections(rep)
    assert p.status == WARN
    assert p.detail == "protections: none: if the PC dies the outputs hold their last value"
