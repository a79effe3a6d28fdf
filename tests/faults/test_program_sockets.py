"""Sockets a URScript program opens (reverse sockets) pass through the fault layer too."""

from __future__ import annotations

import socket
import threading
import time

from urhil.emulator import config
from urhil.emulator.cell import Cell


def server():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    got: list[tuple[float, bytes]] = []

    def run() -> None:
        conn, _ = srv.accept()
        conn.settimeout(5)
        try:
            while data := conn.recv(64):
                got.append((time.monotonic(), data))
        except OSError:
            pass
        got.append((time.monotonic(), b""))  # closed

    threading.Thread(target=run, daemon=True).start()
    return srv, got


def program(port: int) -> str:
    return (f'def talk():\n  socket_open("127.0.0.1", {port}, "rev")\n  sync()\n'
            '  socket_send_int(7, "rev")\n  sleep(5)\nend\n')


def run_until(cell: Cell, done, max_cycles: int = 3000) -> int:
    for n in range(max_cycles):
        cell.cycle()
        if done():
            return n
        time.sleep(0.0002)  # let the server thread run
    return -1


def cycles_until_received(latency_ms: float | None) -> int:
    cell = Cell(config.build(model="ur10e", clock="virtual", boot="running", control_port=None))
    srv, got = server()
    if latency_ms is not None:
        cell.faults.add({"kind": "latency", "arm": "left", "channel": "socket:rev",
                         "direction": "from_arm", "delay": latency_ms / 1e3})
    cell.arms["left"].run_program("talk", program(srv.getsockname()[1]))
    n = run_until(cell, lambda: any(d for _, d in got))
    srv.close()
    return n


def test_latency_on_a_program_socket_delays_what_the_pc_receives():
    nominal = cycles_until_received(None)
    delayed = cycles_until_received(100.0)
    assert 0 <= nominal < 10
    assert delayed >= nominal + 45  # 100 ms = 50 cycles of 2 ms


def test_a_disconnect_fault_closes_a_program_socket():
    cell = Cell(config.build(model="ur10e", clock="virtual", boot="running", control_port=None))
    srv, got = server()
    cell.arms["left"].run_program("talk", program(srv.getsockname()[1]))
    assert run_until(cell, lambda: any(d for _, d in got)) >= 0
    cell.faults.add({"kind": "disconnect", "arm": "left", "channel": "socket:rev", "mode": "fin"})
    assert run_until(cell, lambda: got and got[-1][1] == b"", 500) >= 0
    srv.close()
