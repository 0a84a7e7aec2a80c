"""firmware_host.devices: the one factory of the simulated and the real bench."""

from __future__ import annotations

import pytest

from firmware_host import session
from firmware_host.devices import build_devices
from hal import SinusoidSet
from hal.current_limits import CurrentLimitError

CONFIG = "configs/sim.toml"


def test_sim_coils_get_the_current_limits_of_the_configs_coil_calibration():
    cfg = session.resolve_config(
        CONFIG, ["coils.i_max_amp_x=4.0", "coils.i_max_amp_y=2.5", "sim.f_max_hz=60.0"]
    )
    dev = build_devices(cfg, (0.0, 0.0, 0.0))
    assert dev.coils.limits.i_max_amp == (4.0, 2.5, 5.0)
    assert dev.coils.limits.f_max_hz == 60.0
    dev.coils.open()
    dev.coils.arm()
    try:
        # a command the bench would refuse is refused here too, with the bench's message
        with pytest.raises(CurrentLimitError, match="axis y: 2.6 A over the limit of 2.5 A"):
            dev.coils.write(SinusoidSet(11.0, (1.0, 2.6, 0.0), (0.0, 0.0, 0.0)), 0)
        with pytest.raises(CurrentLimitError, match="f_hz = 61.0 outside"):
            dev.coils.write(SinusoidSet(61.0, (1.0, 1.0, 0.0), (0.0, 0.0, 0.0)), 0)
        dev.coils.write(SinusoidSet(11.0, (4.0, 2.5, 5.0), (0.0, 0.0, 0.0)), 0)
        assert dev.coils.last_command.amp_a == (4.0, 2.5, 5.0)
    finally:
        assert dev.coils.safe().confirmed
        dev.camera.close()
