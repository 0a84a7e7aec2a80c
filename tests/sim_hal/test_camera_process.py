"""The simulated camera's render process hands out frames as views of its shared ring."""

import numpy as np
import pytest

from hal import CameraCalibration, CoilCalibration, CoilParams, FieldCommand
from sim_hal import SimBench, SimParams

MS = 1_000_000


@pytest.fixture
def bench():
    cal = CoilCalibration.from_params(CoilParams())
    b = SimBench(
        SimParams(seed=5), cal, CameraCalibration(), (-10.0, 5.0, 0.2), camera_process=True
    )
    b.coils.open()
    b.coils.arm()
    b.camera.open()
    b.coils.write(cal.currents_for(FieldCommand(60.0, 11.0, 0.2)), 0)
    yield b
    b.camera.close()


def _frames(b, n):
    got = []
    while len(got) < n:
        b.clock.advance(10 * MS)
        f = b.camera.read()
        if f is not None:
            got.append((f, f.image.tobytes()))
    return got


def test_a_frame_is_a_read_only_view_unchanged_while_the_ring_turns(bench):
    cam = bench.camera
    keep = cam.n_slots - cam.latency_ns // cam.period_ns - 1  # the module's promise
    frames = _frames(bench, keep + 1)
    first, first_bytes = frames[0]
    assert not first.image.flags.writeable
    with pytest.raises(ValueError):
        first.image[0, 0] = 0
    # no copy: the image lives in the shared ring
    assert np.shares_memory(first.image, cam._buf)
    # still the same pixels after `keep` more frames were rendered into the ring
    assert first.image.tobytes() == first_bytes
    assert all(f.image.tobytes() == b for f, b in frames)
    assert len({f.seq for f, _ in frames}) == keep + 1


def test_close_while_a_frame_is_held_does_not_raise(bench):
    ((f, _),) = _frames(bench, 1)
    bench.camera.close()
    assert not bench.camera.is_open
    assert f.image.shape == (1024, 1280)


def test_a_render_process_that_died_between_ticks_is_reported_by_the_next_read(bench):
    _frames(bench, 1)
    bench.camera._proc.kill()  # the render process dies while the loop waits
    bench.camera._proc.wait()
    bench.clock.advance(10 * MS)
    bench.idle()  # the catch-up between ticks finds it and must not raise out of the wait
    with pytest.raises(RuntimeError, match="camera process"):
        bench.camera.read()  # the tick's read does: a camera fault in that tick
