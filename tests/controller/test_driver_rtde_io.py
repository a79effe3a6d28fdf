"""RtdeConnection against a small fake controller written here: protocol-1 fallback, NOT_FOUND / IN_USE
exceptions, text messages, divisors, timing arrays and reconnect."""

from __future__ import annotations

import socket
import struct
import threading
from dataclasses import dataclass, field

import pytest
from urhil.controller.driver.rtde import RtdeConnection, RtdeInUse, RtdeNotFound

from tests.integration.wait import until

TYPES = {"timestamp": ("DOUBLE", "d"), "actual_q": ("VECTOR6D", "6d"), "robot_mode": ("INT32", "i"),
         "input_int_register_24": ("INT32", "i")}


def pkg(t: str, payload: bytes = b"") -> bytes:
    return struct.pack(">HB", len(payload) + 3, ord(t)) + payload


class FakeController(threading.Thread):
    def __init__(self, refuse_v2: bool = False, in_use: tuple[str, ...] = (), drop_after: int = 0,
                 major: int = 3) -> None:
        super().__init__(daemon=True)
        self.ls = socket.socket()
        self.ls.bind(("127.0.0.1", 0))
        self.ls.listen(4)
        self.ls.settimeout(0.2)
        self.port = self.ls.getsockname()[1]
        self.refuse_v2, self.in_use, self.drop_after, self.major = refuse_v2, in_use, drop_after, major
        self.protocols: list[int] = []
        self.frequencies: list[float | None] = []
        self.inputs: list[bytes] = []
        self.connections = 0
        self.stop = threading.Event()
        self.t = 100.0

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.ls.accept()
            except TimeoutError:
                continue
            self.connections += 1
            with conn:
                try:
                    self.serve(conn)
                except OSError:
                    pass
        self.ls.close()

    def serve(self, conn: socket.socket) -> None:
        """One connection: answer every whole request, stream a package per 4 ms slice once started."""
        sess = _Session()
        buf = b""
        conn.settimeout(0.004)
        while not self.stop.is_set():
            try:
                data = conn.recv(4096)
                if not data:
                    return
                buf += data
            except TimeoutError:
                pass
            while len(buf) >= 3 and len(buf) >= struct.unpack(">H", buf[:2])[0]:
                size, t = struct.unpack(">HB", buf[:3])
                body, buf = buf[3:size], buf[size:]
                reply = self.answer(sess, chr(t), body)
                if reply:
                    conn.sendall(reply)
            if sess.streaming and self.stream(conn, sess):
                return

    def answer(self, sess: _Session, t: str, body: bytes) -> bytes:
        """The reply to one request (b"": none)."""
        if t == "V":
            want = struct.unpack(">H", body)[0]
            ok = not (want == 2 and self.refuse_v2)
            sess.proto = want if ok else 1
            return pkg("V", bytes([ok]))
        if t == "v":
            return pkg("v", struct.pack(">IIII", self.major, 15, 8, 1))
        if t == "O":
            return self.setup_outputs(sess, body)
        if t == "I":
            names = [n for n in body.decode().split(",") if n]
            types = ",".join("IN_USE" if n in self.in_use else TYPES[n][0] if n in TYPES else "NOT_FOUND"
                             for n in names)
            rid = 0 if "IN_USE" in types or "NOT_FOUND" in types else 1
            return pkg("I", bytes([rid]) + types.encode())
        if t in "SP":
            sess.streaming = t == "S"
            return pkg(t, b"\x01")
        if t == "U":
            self.inputs.append(body)
        return b""

    def setup_outputs(self, sess: _Session, body: bytes) -> bytes:
        if sess.proto == 2:
            self.frequencies.append(struct.unpack(">d", body[:8])[0])
            body = body[8:]
        else:
            self.frequencies.append(None)
        sess.out_names = [n for n in body.decode().split(",") if n]
        types = ",".join(TYPES[n][0] if n in TYPES else "NOT_FOUND" for n in sess.out_names)
        self.protocols.append(sess.proto)
        return pkg("O", (b"\x01" if sess.proto == 2 else b"") + types.encode())

    def stream(self, conn: socket.socket, sess: _Session) -> bool:
        """One data package (the fifth followed by a text message); True: drop the connection now."""
        self.t += 0.008
        vals = b"".join(struct.pack(">" + TYPES[n][1], *([self.t] * 6 if n == "actual_q" else
                                                          [7] if TYPES[n][1] == "i" else [self.t]))
                        for n in sess.out_names)
        conn.sendall(pkg("U", (b"\x01" if sess.proto == 2 else b"") + vals))
        sess.sent += 1
        if sess.sent == 5:
            text = b"hello from the fake"
            conn.sendall(pkg("M", bytes([3]) + text) if sess.proto == 1 else
                         pkg("M", bytes([len(text)]) + text + b"\x04fake\x03"))
        if self.drop_after and sess.sent >= self.drop_after:
            self.drop_after = 0
            return True
        return False


@dataclass
class _Session:
    """What the fake keeps per connection."""

    proto: int = 1
    out_names: list[str] = field(default_factory=list)
    streaming: bool = False
    sent: int = 0


@pytest.fixture
def fake():
    fakes: list[FakeController] = []

    def make(**kw) -> FakeController:
        f = FakeController(**kw)
        f.start()
        fakes.append(f)
        return f

    yield make
    for f in fakes:
        f.stop.set()
        f.join(2.0)


def test_protocol_2_streams_with_timing_and_texts(fake) -> None:
    f = fake()
    texts = []
    got = []
    with RtdeConnection("127.0.0.1", f.port, ["timestamp", "actual_q", "robot_mode"], inputs=[["input_int_register_24"]],
                        on_text=texts.append, on_package=got.append) as c:
        assert c.protocol == 2 and f.frequencies == [125.0] and c.version is not None and c.version.major == 3
        first = c.wait_next(timeout=30.0)
        while c.packages < 40:
            c.wait_next(timeout=30.0)
        assert c.output_types == {"timestamp": "DOUBLE", "actual_q": "VECTOR6D", "robot_mode": "INT32"}
        s = c.latest
        assert s is not None and s.values["robot_mode"] == 7 and s.values["actual_q"] == (s.timestamp,) * 6
        assert s.seq > first.seq and s.arrival_ns >= first.arrival_ns
        arrivals, stamps = c.take_timing()
        assert len(arrivals) == len(stamps) >= 40 and list(arrivals) == sorted(arrivals)
        assert all(abs(b - a - 0.008) < 1e-9 for a, b in zip(stamps, stamps[1:], strict=False))
        assert c.gaps == 0 and len(got) >= 40
        c.send_inputs(0, [123])
        until(lambda: f.inputs, 30, "the input package at the fake controller")
        assert f.inputs == [b"\x01" + struct.pack(">i", 123)]
    assert [(t.level, t.message, t.source) for t in texts] == [(3, "hello from the fake", "fake")]


def test_falls_back_to_protocol_1_and_divides_the_rate(fake) -> None:
    f = fake(refuse_v2=True)
    with RtdeConnection("127.0.0.1", f.port, ["timestamp"], divisor=4) as c:
        assert c.protocol == 1 and f.protocols == [1] and f.frequencies == [None]
        while c.packages < 40:
            c.wait_next(timeout=30.0)
        delivered = c.latest.seq if c.latest else 0
        assert delivered % 4 == 0  # every 4th package is delivered, all are timed
        assert len(c.take_timing()[0]) >= 40
        assert any(t.message == "hello from the fake" and t.level == 3 for t in c.texts)


def test_not_found_and_in_use_name_the_fields(fake) -> None:
    f = fake(in_use=("input_int_register_24",))
    with pytest.raises(RtdeNotFound) as e:
        RtdeConnection("127.0.0.1", f.port, ["timestamp", "no_such", "neither"]).connect()
    assert e.value.fields == ["no_such", "neither"]
    with pytest.raises(RtdeInUse) as e2:
        RtdeConnection("127.0.0.1", f.port, ["timestamp"], inputs=[["input_int_register_24"]]).connect()
    assert e2.value.fields == ["input_int_register_24"]


def test_reconnects_after_the_controller_drops_the_link(fake) -> None:
    f = fake(drop_after=20)
    states = []
    with RtdeConnection("127.0.0.1", f.port, ["timestamp"], reconnect=True, reconnect_delay=0.05,
                        on_connection=states.append) as c:
        until(lambda: c.reconnects >= 1 and c.packages >= 40, 30, "a reconnect and 40 packages")
        assert c.reconnects == 1 and f.connections == 2 and c.packages >= 40
        assert states[:3] == [True, False, True] and c.connected
