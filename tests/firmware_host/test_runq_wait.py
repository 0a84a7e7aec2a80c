"""The loop thread's run-queue wait per tick (firmware_host.realtime.RunQueueWait): the
kernel's figure parsed exactly, the watched thread fixed at open(), and unknown (NaN) where
the kernel does not say, never 0."""

import math
import os
import threading

import pytest

from firmware_host import realtime
from firmware_host.realtime import RunQueueWait

HAS_SCHEDSTAT = os.path.exists("/proc/thread-self/schedstat")


class _Schedstat:
    """Stands in for os.pread on the schedstat file: the lines given, one per read."""

    def __init__(self, *lines: bytes) -> None:
        self.lines = list(lines)

    def __call__(self, fd: int, n: int, offset: int) -> bytes:
        assert offset == 0  # the whole file, from its start, each time
        return self.lines.pop(0)


def test_the_wait_since_the_mark_is_the_kernels_second_field_in_us(monkeypatch):
    monkeypatch.setattr(realtime.os, "open", lambda path, flags: 99)
    monkeypatch.setattr(realtime.os, "close", lambda fd: None)
    # "cpu time ns, run-queue wait ns, time slices"
    fake = _Schedstat(b"5000 1000 3\n", b"5000 1000 3\n", b"9000 251500 4\n", b"9100 251500 5\n")
    monkeypatch.setattr(realtime.os, "pread", fake)
    w = RunQueueWait()
    assert w.open()  # reads once, to see that the kernel says
    w.mark()
    assert w.since_mark_us() == 250.5
    assert w.since_mark_us() == 250.5  # since the same mark: CPU time and slices are not it
    w.close()
    assert not fake.lines


def test_unknown_is_nan_before_open_after_close_and_where_the_kernel_does_not_say(monkeypatch):
    w = RunQueueWait()
    w.mark()
    assert math.isnan(w.since_mark_us())  # never opened: unknown, not "no wait"

    def refused(path, flags):
        raise FileNotFoundError(path)

    with monkeypatch.context() as m:
        m.setattr(realtime.os, "open", refused)  # a kernel without schedstat
        assert not w.open()
    w.mark()
    assert math.isnan(w.since_mark_us())

    with monkeypatch.context() as m:  # a file that does not read as the kernel's
        m.setattr(realtime.os, "open", lambda path, flags: 99)
        closed = []
        m.setattr(realtime.os, "close", closed.append)
        m.setattr(realtime.os, "pread", lambda fd, n, off: b"garbage\n")
        assert not w.open() and closed == [99]  # and the file is not left open
    w.mark()
    assert math.isnan(w.since_mark_us())


@pytest.mark.skipif(not HAS_SCHEDSTAT, reason="this kernel has no /proc/thread-self/schedstat")
def test_the_file_is_the_opening_threads_whoever_reads_it():
    w = RunQueueWait()
    opened = threading.Event()
    done = threading.Event()
    tid: list[int] = []

    def watched() -> None:
        tid.append(threading.get_native_id())
        assert w.open()
        opened.set()
        done.wait(30.0)

    t = threading.Thread(target=watched, daemon=True)
    t.start()
    assert opened.wait(30.0)
    try:
        # read here, on another thread: the figure is that of the thread that opened it (the
        # kernel's counter only grows: read between two reads of that thread's own file)

        def theirs() -> int:
            with open(f"/proc/self/task/{tid[0]}/schedstat") as f:
                return int(f.read().split()[1])

        before = theirs()
        read = w._read_ns()
        assert before <= read <= theirs()
        w.mark()
        assert w.since_mark_us() >= 0.0
    finally:
        done.set()
        t.join(30.0)
        w.close()
