"""controller.perception.cloud_client against real sockets: a scripted server (drops, reconnects,
garbage) and an in-process cell whose cycles the test runs."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
from urhil.controller.perception.cloud_client import CloudClient
from urhil.emulator.protocols.pointcloud import encode_cloud


def _frame(seq: int, n: int = 4) -> bytes:
    pts = np.arange(n * 3, dtype=np.float32).reshape(n, 3) + seq
    return encode_cloud(seq, seq * 100, seq * 100 + 50, (0, 0, 1), (1, 0, 0, 0), 4, 4, pts)


class ScriptedServer:
    """Serves one script per connection: a list of byte strings, then closes."""

    def __init__(self, scripts: list[list[bytes]]) -> None:
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(4)
        self.port = self.srv.getsockname()[1]
        self.scripts = scripts
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        for script in self.scripts:
            conn, _ = self.srv.accept()
            with conn:
                for piece in script:
                    conn.sendall(piece)
                time.sleep(0.05)
        self.done.set()

    def close(self) -> None:
        self.srv.close()


def _until(pred, timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_newest_cloud_drops_and_reconnects():
    a = _frame(0) + _frame(1) + _frame(5)
    srv = ScriptedServer([[a[:50], a[50:300], a[300:]], [_frame(6)[:7], _frame(6)[7:]]])
    with CloudClient("127.0.0.1", srv.port, reconnect_delay=0.05) as cc:
        assert _until(lambda: cc.stats()["last_seq"] == 6)
        s = cc.stats()
        assert s["received"] == 4 and s["dropped"] == 3 and s["connects"] == 2 and s["format_errors"] == 0
        c = cc.take()
        assert c.seq == 6 and c.t_end_ns == 650 and c.points[0].tolist() == [6.0, 7.0, 8.0]
        assert cc.take() is None and cc.latest is c
        assert cc.stats()["overwritten"] == 3  # 0, 1 and 5 were replaced before anyone took them
        assert cc.wait(min_seq=7, timeout=0.2) is None
    srv.close()


def test_a_broken_stream_is_dropped_and_the_client_reconnects():
    srv = ScriptedServer([[_frame(0) + b"garbage" * 20], [_frame(1)]])
    with CloudClient("127.0.0.1", srv.port, reconnect_delay=0.05) as cc:
        assert cc.wait(min_seq=1, timeout=10) is not None
        s = cc.stats()
        assert s["format_errors"] == 1 and s["connects"] == 2 and s["received"] == 2
    srv.close()


def test_nothing_listening_is_not_an_error_and_stop_is_prompt():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    # A reconnect delay far beyond stop()'s 5 s join: only a stop that wakes the thread out of its
    # wait (not one that waits the delay out) ends it in time, on any host.
    cc = CloudClient("127.0.0.1", port, reconnect_delay=600.0).start()
    time.sleep(0.2)  # the stimulus: a refused connect or a few, then the wait between attempts
    cc.stop()
    assert cc.stats()["connects"] == 0 and cc.latest is None
    assert not cc._thread.is_alive()


def test_clouds_of_a_cell(cloud_cell):
    cell, _ = cloud_cell("ur10e", sensors=[{"rate": 50, "width": 40, "height": 30}])
    with CloudClient(*cell.sensor_endpoint("depth"), reconnect_delay=0.05) as cc:
        assert _until(lambda: cc.connected)
        cell.reactor.poll()  # accept it
        for _ in range(100):  # ten clouds of 10 cycles each
            cell.cycle()
        assert _until(lambda: cc.stats()["last_seq"] == 9)
        c = cc.latest
        assert (c.width, c.height) == (40, 30) and len(c) > 100 and c.t_end_ns == cell.cell_time_ns(100)
        # The server closes: the client is back on the next clouds.
        for conn in list(cell.sensor_services["depth"].conns):
            conn.close()
        assert _until(lambda: cc.stats()["connects"] == 2)
        cell.reactor.poll()
        for _ in range(30):
            cell.cycle()
        assert _until(lambda: cc.stats()["last_seq"] == 12)
        assert cc.stats()["dropped"] == 0
