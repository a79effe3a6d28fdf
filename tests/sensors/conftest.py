from __future__ import annotations

import socket

import pytest
from urhil.controller.perception.cloud_codec import CloudDecoder
from urhil.emulator import config
from urhil.emulator.cell import Cell
from urhil.emulator.process import SubnetLease


@pytest.fixture
def lease():
    lease = SubnetLease.acquire()
    yield lease
    lease.release()


class CloudReader:
    """A raw TCP client of a cell's cloud port, read after each cycle the test runs."""

    def __init__(self, cell: Cell, sensor: str) -> None:
        self.cell = cell
        self.sock = socket.create_connection(cell.sensor_endpoint(sensor), timeout=2)
        self.sock.setblocking(False)
        self.decoder = CloudDecoder()
        self.clouds: list = []

    def read(self) -> None:
        while True:
            try:
                data = self.sock.recv(1 << 20)
            except BlockingIOError:
                return
            if not data:
                return
            self.clouds += self.decoder.feed(data)

    def step(self, cycles: int) -> None:
        for _ in range(cycles):
            self.cell.cycle()
            self.read()

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def cloud_cell(lease):
    """make(model, sensors=[...], objects=[...]) -> a virtual-clock cell with servers up."""
    cells: list[Cell] = []
    readers: list[CloudReader] = []

    def make(model: str = "ur10", sensors=({},), objects=()) -> tuple[Cell, CloudReader | None]:
        n = 2 + 2 * len(cells)  # each cell its own addresses in the leased /24
        cfg = config.build(model=model, clock="virtual", boot="running", control_port=None,
                           arm_overrides=[{"host": lease.host(n)}, {"host": lease.host(n + 1)}])
        config.add_objects(cfg, list(objects))
        config.add_sensors(cfg, [dict(s) for s in sensors])
        c = Cell(cfg)
        c.start_servers()
        cells.append(c)
        r = None
        if c.sensors:
            r = CloudReader(c, next(iter(c.sensors)))
            readers.append(r)
        return c, r

    yield make
    for r in readers:
        r.close()
    for c in cells:
        c.reactor.close()
