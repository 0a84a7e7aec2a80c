"""The record and frame rings: what the loop publishes, the server reads whole or not at all."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest

from firmware_host.console.ring import FrameRing, RecordRing, ShmRecordSink
from firmware_host.ticklog import IDX, N_FIELDS, RECORD_DTYPE


def _record(n: int) -> np.ndarray:
    r = np.full(N_FIELDS, float(n))
    return r


@pytest.fixture
def ring():
    r = RecordRing.create(8)
    yield r
    r.close()


def test_reader_in_another_mapping_sees_the_newest_record(ring):
    reader = RecordRing.attach(ring.name)
    try:
        assert reader.latest() is None
        for n in range(3):
            ring.write(_record(n))
        idx, rec = reader.latest()
        assert idx == 2 and (rec == 2.0).all()
    finally:
        reader.close()


def test_structured_record_row_is_published_by_field(ring):
    row = np.zeros((), RECORD_DTYPE)
    row["b_gauss"] = 60.0
    row["tick"] = 7
    ring.write(row)
    _, rec = ring.latest()
    assert rec[IDX["b_gauss"]] == 60.0 and rec[IDX["tick"]] == 7


def test_wrap_around_keeps_the_newest_and_counts_what_was_lost(ring):
    for n in range(20):
        ring.write(_record(n))
    recs, nxt = ring.read_since(0)
    assert nxt == 20
    # the 7 newest (the slot next to be rewritten is not trusted), in order
    assert recs[:, 0].tolist() == [float(n) for n in range(13, 20)]
    assert ring.dropped == 13
    more, nxt = ring.read_since(nxt)
    assert len(more) == 0 and nxt == 20
    ring.write(_record(20))
    more, _ = ring.read_since(nxt)
    assert more[:, 0].tolist() == [20.0]


def test_record_being_written_is_dropped_not_delivered(ring):
    ring.write(_record(0))
    ring.write(_record(1))
    ring._seq[1] = 2 * 1 + 1  # the writer is inside slot 1 (odd sequence word)
    assert ring.latest() is None
    assert ring.dropped >= 1
    recs, _ = ring.read_since(0)
    assert recs[:, 0].tolist() == [0.0]


def test_attach_refuses_a_block_of_another_kind():
    frames = FrameRing.create((4, 4))
    try:
        with pytest.raises(ValueError, match="record ring"):
            RecordRing.attach(frames.name)
    finally:
        frames.close()


def _write_frames(name: str, n_frames: int, ready) -> None:
    ring = FrameRing.attach(name)
    img = np.empty((256, 512), np.uint8)
    ready.set()
    for n in range(n_frames):
        img.fill(n % 256)
        ring.write(img, frame_seq=n, t_ns=1000 * n, tick=n)
    ring.close()


def _write_records(name: str, n_records: int, ready) -> None:
    ring = RecordRing.attach(name)
    rec = np.empty(N_FIELDS)
    ready.set()
    for n in range(n_records):
        rec.fill(n)
        ring.write(rec)
    ring.close()


def test_frames_read_under_a_concurrent_writer_process_are_never_torn():
    ring = FrameRing.create((256, 512), n_slots=2)
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    p = ctx.Process(target=_write_frames, args=(ring.name, 3000, ready))
    p.start()
    try:
        assert ready.wait(60)
        got, after = 0, 0
        while p.is_alive() or ring.count > after:
            f = ring.latest(after)
            if f is None:
                continue
            # a frame is delivered whole: every pixel from the same write, with its metadata
            assert f.image.shape == (256, 512)
            assert f.image.min() == f.image.max() == f.frame_seq % 256
            assert f.t_ns == 1000 * f.frame_seq and f.tick == f.frame_seq
            after = f.index + 1
            got += 1
        p.join(60)
        assert p.exitcode == 0
        assert ring.count == 3000 and got >= 1
        last = ring.latest(0)
        assert last.frame_seq == 2999
    finally:
        if p.is_alive():
            p.kill()
        ring.close()


def test_records_read_under_a_concurrent_writer_process_are_never_torn():
    ring = RecordRing.create(4)
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    p = ctx.Process(target=_write_records, args=(ring.name, 100_000, ready))
    p.start()
    try:
        assert ready.wait(60)
        nxt = 0
        seen = 0
        while p.is_alive() or ring.count > nxt:
            recs, nxt_new = ring.read_since(nxt)
            for r in recs:
                assert (r == r[0]).all()  # one write's values in every field
            if len(recs):
                assert np.all(np.diff(recs[:, 0]) > 0) and recs[-1, 0] < nxt_new
            seen += len(recs)
            nxt = nxt_new
        p.join(60)
        assert p.exitcode == 0
        assert seen >= 1 and seen + ring.dropped == 100_000
    finally:
        if p.is_alive():
            p.kill()
        ring.close()


def test_sink_copies_every_record_and_every_nth_frame():
    records, frames = RecordRing.create(64), FrameRing.create((8, 8))
    try:
        sink = ShmRecordSink(records, frames, frame_every=5)
        img = np.zeros((8, 8), np.uint8)
        for n in range(12):
            rec = np.full(N_FIELDS, np.nan)
            rec[IDX["tick"]], rec[IDX["frame_seq"]], rec[IDX["frame_t_ns"]] = n, n, 10 * n
            img.fill(n)
            sink.publish(rec, img)
        assert records.count == 12
        assert frames.count == 3  # ticks 0, 5, 10
        f = frames.latest()
        assert (f.frame_seq, f.t_ns, f.tick) == (10, 100, 10) and (f.image == 10).all()
        sink.publish(rec, None)  # no frame offered: only the record
        assert records.count == 13 and frames.count == 3
    finally:
        records.close()
        frames.close()


def test_frame_too_big_for_the_ring_is_dropped_and_counted():
    frames = FrameRing.create((4, 4))
    try:
        assert not frames.write(np.zeros((8, 8), np.uint8), 1, 1, 1)
        assert frames.dropped == 1 and frames.latest() is None
        assert frames.write(np.zeros((2, 4, 2), np.uint8), 1, 1, 1)  # fits
        assert frames.latest().image.shape == (2, 4, 2)
    finally:
        frames.close()


def test_publish_copies_into_the_ring_without_new_buffers():
    import tracemalloc

    records, frames = RecordRing.create(64), FrameRing.create((1024, 1280))
    try:
        sink = ShmRecordSink(records, frames, frame_every=1)
        rec = np.zeros(N_FIELDS)
        img = np.zeros((1024, 1280), np.uint8)
        sink.publish(rec, img)  # warm: first-call caches
        tracemalloc.start()
        try:
            tracemalloc.reset_peak()
            before, _ = tracemalloc.get_traced_memory()
            for _ in range(100):
                sink.publish(rec, img)
            after, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert frames.count == 101
        assert peak - before < 16_384  # a frame is 1.3 MB: it was never copied into a new one
        assert after - before < 4_096  # nothing kept per call
    finally:
        records.close()
        frames.close()


def test_frame_ring_room_is_what_the_acking_reader_freed_less_the_slot_being_written():
    ring = FrameRing.create((4, 5), n_slots=4)
    reader = FrameRing.attach(ring.name)
    try:
        image = np.zeros((4, 5), np.uint8)
        assert ring.room() == 3  # read_since skips the oldest slot, which may be mid-write
        for k in range(3):
            ring.write(image, frame_seq=k, t_ns=k, tick=k)
        assert ring.room() == 0  # one more and the reader would lose frame 0
        got, nxt = reader.read_since(0)
        assert [f.frame_seq for f in got] == [0, 1, 2]  # at room 0 nothing is lost yet
        reader.ack(nxt, len(got))
        assert ring.room() == 3 and ring.taken == 3
        for k in range(3, 9):  # the writer that does not wait: 3 frames past its room
            ring.write(image, frame_seq=k, t_ns=k, tick=k)
        got, nxt = reader.read_since(nxt)
        reader.ack(nxt, 3 + len(got))
        assert [f.frame_seq for f in got] == [6, 7, 8]
        assert ring.count - ring.taken == 3  # the writer counts what the reader missed
    finally:
        reader.close()
        ring.close()
