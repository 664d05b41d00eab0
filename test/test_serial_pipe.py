"""Tests of the in-memory serial pipe pair."""

import threading
import time

import pytest
import serial

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair


def test_bytes_cross_in_both_directions():
    a, b = serial_pipe_pair()
    assert a.write(b'\x01\x02\x03') == 3
    assert b.in_waiting == 3
    assert a.in_waiting == 0
    b.timeout = 0
    assert b.read(2) == b'\x01\x02'
    assert b.read(5) == b'\x03'
    b.write(bytearray(b'xy'))
    a.timeout = 0
    assert a.read(10) == b'xy'


def test_zero_timeout_returns_at_once_with_what_is_there():
    a, b = serial_pipe_pair()
    b.timeout = 0
    assert b.read(4) == b''
    a.write(b'ab')
    assert b.read(4) == b'ab'


def test_positive_timeout_returns_short_read_after_waiting():
    a, b = serial_pipe_pair()
    b.timeout = 0.05
    a.write(b'z')
    start = time.monotonic()
    assert b.read(3) == b'z'
    # It waited for the missing bytes instead of returning at once.
    assert time.monotonic() - start >= 0.04


def test_blocking_read_is_woken_by_a_writer_thread():
    a, b = serial_pipe_pair()
    b.timeout = 2.0
    writer = threading.Timer(0.02, a.write, args=(b'hello',))
    writer.start()
    assert b.read(5) == b'hello'
    writer.join()


def test_none_timeout_blocks_until_peer_closes():
    a, b = serial_pipe_pair()
    b.timeout = None
    closer = threading.Timer(0.02, a.close)
    a.write(b'q')
    closer.start()
    assert b.read(4) == b'q'
    closer.join()


def test_reset_buffers_discard_pending_bytes():
    a, b = serial_pipe_pair()
    a.write(b'1234')
    b.reset_input_buffer()
    assert b.in_waiting == 0
    a.write(b'56')
    a.reset_output_buffer()
    assert b.in_waiting == 0
    a.flush()


def test_closed_end_raises_port_not_open():
    a, b = serial_pipe_pair()
    assert a.is_open
    a.close()
    assert not a.is_open
    with pytest.raises(serial.SerialException):
        a.write(b'x')
    with pytest.raises(serial.SerialException):
        a.read(1)
    a.close()


def test_bad_arguments_are_rejected():
    a, _ = serial_pipe_pair()
    with pytest.raises(TypeError):
        a.write('text')
    with pytest.raises(ValueError):
        a.read(-1)
    a.timeout = -1
    with pytest.raises(ValueError, match='timeout'):
        a.read(1)
    with pytest.raises(ValueError, match='callable'):
        a.set_receive_callback(3)


def test_receive_callback_answers_in_the_writer_thread():
    a, b = serial_pipe_pair()
    b.timeout = 0

    def echo_upper(end):
        end.write(end.read(end.in_waiting).upper())

    b.set_receive_callback(echo_upper)
    a.timeout = 0
    a.write(b'ping')
    # The reply is already there: no thread, no wait.
    assert a.read(4) == b'PING'
    b.set_receive_callback(None)
    a.write(b'x')
    assert a.read(1) == b''


def test_concurrent_writers_lose_no_bytes():
    a, b = serial_pipe_pair()
    chunks = 200

    def writer(tag):
        for _ in range(chunks):
            a.write(tag * 3)

    threads = [threading.Thread(target=writer, args=(bytes([t]),)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    b.timeout = 1.0
    data = b.read(4 * chunks * 3)
    assert len(data) == 4 * chunks * 3
    for t in range(4):
        assert data.count(bytes([t])) == chunks * 3
    # Writes are atomic: every 3-byte chunk stays together.
    assert all(data[i] == data[i + 1] == data[i + 2] for i in range(0, len(data), 3))


def test_context_manager_closes():
    a, b = serial_pipe_pair('dev')
    with a as end:
        assert end is a
        assert 'dev' in repr(a)
    assert not a.is_open
    assert b.is_open
