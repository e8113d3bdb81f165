"""The wire between the harness and a worker (:mod:`benchmark.harness.channel`), over real pipes: a
message comes back as it was sent whatever its size, and a reader that gets something that is
not a whole message, or nothing in time, says so instead of hanging or guessing."""

from __future__ import annotations

import os
import struct
import threading
import time

import numpy as np
import pytest

from benchmark.harness.channel import ChannelClosed, ChannelTimeout, Reader, receive, send


@pytest.fixture
def pipe():
    read, write = os.pipe()
    yield read, write
    for fd in (read, write):
        try:
            os.close(fd)
        except OSError:
            pass


def _arrays(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(n)
    return {"points": rng.normal(size=(n, 3)).astype(np.float32), "faces": rng.integers(0, 9, (n, 3)).astype(np.int64),
            "mask": rng.random(n) < 0.5, "empty": np.zeros((0, 3), np.float64)}


@pytest.mark.parametrize("n", [1, 1000, 200_000])          # the last is 8 MB: many times a pipe's buffer
def test_a_message_comes_back_as_sent_whatever_its_size(pipe, n):
    read, write = pipe
    sent = _arrays(n)
    os.set_blocking(read, False)
    writer = threading.Thread(target=send, args=(write, {"op": "query", "n": n}, sent))
    writer.start()
    header, arrays = receive(Reader(read), time.monotonic() + 30)
    writer.join()
    assert header == {"op": "query", "n": n}
    assert list(arrays) == list(sent)
    for name, a in sent.items():
        assert arrays[name].dtype == a.dtype and arrays[name].shape == a.shape
        np.testing.assert_array_equal(arrays[name], a)
        assert arrays[name].flags.writeable


def test_two_messages_in_one_read_are_two_messages(pipe):
    read, write = pipe
    send(write, {"k": 1}, {"a": np.arange(3, dtype=np.int32)})
    send(write, {"k": 2}, {"a": np.arange(5, dtype=np.int32)})
    reader = Reader(read)
    first, second = receive(reader), receive(reader)
    assert first[0] == {"k": 1} and second[0] == {"k": 2}
    np.testing.assert_array_equal(second[1]["a"], np.arange(5))


def test_a_message_cut_short_is_a_closed_channel(pipe):
    read, write = pipe
    head = b'{"op": "query", "arrays": [["points", "float32", [1000, 3]]]}'
    os.write(write, struct.pack("<Q", len(head)) + head + b"\0" * 100)
    os.close(write)
    with pytest.raises(ChannelClosed, match="closed the pipe"):
        receive(Reader(read), time.monotonic() + 5)


@pytest.mark.parametrize("payload", [b"not json at all", b'{"op": "query"}', b'[1, 2]',
                                     b'{"arrays": [["x", "object", [1]]]}'])
def test_what_is_not_a_message_is_a_closed_channel(pipe, payload):
    read, write = pipe
    os.write(write, struct.pack("<Q", len(payload)) + payload)
    with pytest.raises(ChannelClosed):
        receive(Reader(read), time.monotonic() + 5)


def test_a_header_too_long_is_refused_before_it_is_read(pipe):
    read, write = pipe
    os.write(write, struct.pack("<Q", 1 << 40))
    with pytest.raises(ChannelClosed, match="a header of"):
        receive(Reader(read), time.monotonic() + 5)


def test_silence_past_the_deadline_is_a_timeout(pipe):
    read, _ = pipe
    os.set_blocking(read, False)
    with pytest.raises(ChannelTimeout):
        receive(Reader(read), time.monotonic() + 0.2)


def test_a_writer_whose_reader_stops_reading_times_out(pipe):
    _, write = pipe
    os.set_blocking(write, False)
    with pytest.raises(ChannelTimeout, match="stopped reading"):
        send(write, {"op": "query"}, {"points": np.zeros((1_000_000, 3), np.float32)}, time.monotonic() + 0.2)


def test_a_reader_kept_awake_polls_then_sleeps_and_gets_every_message(pipe):
    """``awake_s`` polls the pipe before sleeping in ``select``: a message that comes within it
    finds the reader polling, never asleep; one that comes after it finds it asleep; both arrive
    whole. The reader counts its polls and its sleeps (no clock is read, so a loaded machine
    cannot fail this)."""
    read, write = pipe
    os.set_blocking(read, False)
    reader = Reader(read)
    for delay, awake, slept in ((0.05, 5.0, False), (0.15, 0.02, True)):
        polls, sleeps = reader.polls, reader.sleeps
        threading.Timer(delay, send, args=(write, {"op": "query", "delay": delay}, {"x": np.arange(3.0)})).start()
        header, arrays = receive(reader, deadline=time.monotonic() + 10.0, awake_s=awake)
        assert header["delay"] == delay and arrays["x"].tolist() == [0.0, 1.0, 2.0]
        assert reader.polls > polls and (reader.sleeps > sleeps) == slept
