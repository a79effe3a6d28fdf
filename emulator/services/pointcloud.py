"""Point-cloud service (docs/pointcloud.md): every cloud of one depth sensor to every client.

A cell-level service (the sensor belongs to the cell, not to an arm): its connections carry arm
"cell" and channel "pointcloud:<sensor>" through the fault-aware transport. A cloud is encoded
once for all clients and sent as droppable, so a client that does not keep up loses whole
frames (the sequence shows the gap) and never stalls the cell. Input is read and ignored.
"""

from __future__ import annotations

from urhil.emulator.protocols.pointcloud import encode
from urhil.emulator.transport.tcp import Connection

CELL = "cell"


class PointCloudService:
    def __init__(self, sensor) -> None:
        self.sensor = sensor
        self.channel = f"pointcloud:{sensor.spec.name}"
        self.conns: list[Connection] = []
        self.frames_offered = 0  # frames handed to connections (dropped ones included)
        self.bytes_encoded = 0

    def on_accept(self, conn: Connection) -> None:
        self.conns.append(conn)

    def on_data(self, conn: Connection, data: bytes) -> None:
        pass  # the stream is one-way

    def on_close(self, conn: Connection) -> None:
        if conn in self.conns:
            self.conns.remove(conn)

    def publish(self, cloud) -> None:
        if not self.conns:
            return  # nobody listens: no encoding either
        data = encode(cloud)
        self.bytes_encoded += len(data)
        for c in self.conns:
            c.send(data, droppable=True)
            self.frames_offered += 1

    def dropped(self) -> int:
        return sum(c.dropped_packages for c in self.conns)
