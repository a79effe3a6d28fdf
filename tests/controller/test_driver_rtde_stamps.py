"""Kernel receive timestamps in RtdeConnection's IO layer (controller/driver/rtde.py): a read's
arrival time is when the data reached the socket, not when the thread got round to reading it;
coalesced sends share the newest one; without the option the time is taken after the read."""

from __future__ import annotations

import socket
import sys
import time

import pytest
from urhil.controller.driver import rtde
from urhil.controller.driver.rtde import RtdeConnection

from tests.controller.test_driver_rtde_io import FakeController
from tests.integration.wait import until

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS is Linux")


def pair(kernel: bool) -> tuple[RtdeConnection, socket.socket, socket.socket]:
    ls = socket.socket()
    ls.bind(("127.0.0.1", 0))
    ls.listen(1)
    cli = socket.create_connection(ls.getsockname())
    srv, _ = ls.accept()
    ls.close()
    conn = RtdeConnection("127.0.0.1", kernel_stamps=kernel)
    if kernel:  # what _handshake does to its socket
        cli.setsockopt(socket.SOL_SOCKET, rtde.SO_TIMESTAMPNS, 1)
        conn._stamping = True
    return conn, cli, srv


@pytest.mark.parametrize("kernel", [True, False])
def test_arrival_is_the_kernel_stamp_not_the_read(kernel: bool) -> None:
    conn, cli, srv = pair(kernel)
    try:
        sent = time.perf_counter_ns()
        srv.sendall(b"first")
        time.sleep(0.05)  # the stimulus: the reader is late by 50 ms (a busy GIL, a busy core) ...
        srv.sendall(b"second")
        time.sleep(0.05)  # ... and reads 50 ms after the second send (sleeps last at least that long)
        read_at = time.perf_counter_ns()
        data, arrival = conn._recv(cli)
        assert data == b"firstsecond"
        if kernel:
            # both sends in one read: the newest segment's stamp, ~50 ms after the first send and
            # ~50 ms before the read (bounds far wider than any scheduling noise)
            assert sent + 30e6 < arrival < read_at - 30e6
            assert (conn.stamped_reads, conn.fallback_reads) == (1, 0)
        else:
            assert arrival >= read_at
            assert conn.stamped_reads == 0
    finally:
        cli.close()
        srv.close()


def test_realtime_offset_maps_the_wall_clock_onto_perf_counter() -> None:
    off = rtde.realtime_offset_ns()
    before = time.perf_counter_ns()
    mapped = time.clock_gettime_ns(time.CLOCK_REALTIME) + off
    after = time.perf_counter_ns()
    # The wall-clock reading maps into the perf_counter reads around it, within the offset's own
    # error (5 ms: half the narrowest of its five back-to-back windows); a preemption of this
    # test between its reads only widens the bracket.
    assert before - 5e6 < mapped < after + 5e6


def test_a_live_connection_times_every_read_by_the_kernel() -> None:
    fake = FakeController()
    fake.start()
    try:
        with RtdeConnection("127.0.0.1", fake.port, ["timestamp", "actual_q"], frequency=125.0,
                            kernel_stamps=True) as c:
            c.wait_next(timeout=30.0)
            until(lambda: c.stamped_reads + c.fallback_reads > 5, 30, "six reads")
            arrivals, stamps = c.take_timing()
            assert len(arrivals) > 5
            assert c.stamped_reads > 5 and c.fallback_reads == 0
            assert all(b >= a for a, b in zip(arrivals, arrivals[1:], strict=False))
            assert arrivals[-1] <= time.perf_counter_ns()
    finally:
        fake.stop.set()
        fake.join(2.0)
