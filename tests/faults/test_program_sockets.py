"""Sockets a URScript program opens (reverse sockets) pass through the fault layer too.

On the virtual clock, counted in cycles: when the arm's socket wrote its bytes (its own byte
count, which no thread timing changes); the PC side then only has to see them, however late its
thread runs."""

from __future__ import annotations

import socket
import threading
import time

from urhil.emulator import config
from urhil.emulator.cell import Cell

from tests.integration.wait import until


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
    return -1


def rev(cell: Cell):
    """The program's socket "rev" (None before it opened and after it closed)."""
    return cell.arms["left"].script_host.sockets.socks.get("rev")


def cycles_until_received(latency_ms: float | None) -> int:
    cell = Cell(config.build(model="ur10e", clock="virtual", boot="running", control_port=None))
    srv, got = server()
    if latency_ms is not None:
        cell.faults.add({"kind": "latency", "arm": "left", "channel": "socket:rev",
                         "direction": "from_arm", "delay": latency_ms / 1e3})
    cell.arms["left"].run_program("talk", program(srv.getsockname()[1]))
    n = run_until(cell, lambda: (s := rev(cell)) is not None and s.bytes_out > 0)  # written out
    until(lambda: any(d for _, d in got), 60, "the PC to receive the int")
    srv.close()
    return n


def test_latency_on_a_program_socket_delays_what_the_pc_receives():
    nominal = cycles_until_received(None)
    delayed = cycles_until_received(100.0)
    assert 0 <= nominal < 10
    assert delayed == nominal + 50  # 100 ms = 50 cycles of 2 ms, exactly on the virtual clock


def test_a_disconnect_fault_closes_a_program_socket():
    cell = Cell(config.build(model="ur10e", clock="virtual", boot="running", control_port=None))
    srv, got = server()
    cell.arms["left"].run_program("talk", program(srv.getsockname()[1]))
    assert run_until(cell, lambda: (s := rev(cell)) is not None and s.bytes_out > 0) >= 0
    until(lambda: any(d for _, d in got), 60, "the PC to receive the int")
    cell.faults.add({"kind": "disconnect", "arm": "left", "channel": "socket:rev", "mode": "fin"})
    # The fault closes the arm's socket (during the program's sleep), at once in the cell ...
    assert run_until(cell, lambda: (s := rev(cell)) is None or s.sock.fileno() == -1, 500) >= 0
    until(lambda: got and got[-1][1] == b"", 60, "the PC to see the close")  # ... and the PC sees it
    srv.close()
