"""A small client of a point-cloud stream (docs/pointcloud.md): keeps the newest cloud.

One background thread connects, reads with a selector, decodes (``cloud_codec``) and keeps only
the newest cloud; the caller never blocks unless it asks to wait. It reconnects after the
server closes, a refused connect or a broken stream (``reconnect_delay`` apart), and counts:

* ``dropped``: clouds the sensor published that this client never received (gaps in the
  sequence; the server drops frames for a client that does not keep up, and while it was
  disconnected nothing arrives),
* ``overwritten``: clouds received but replaced by a newer one before ``take()`` got them,
* ``received``, ``connects``, ``format_errors``.

``on_cloud`` (optional) is called on the client's thread with every cloud received, in order,
before it becomes ``latest`` (controller.perception.feed keeps the few it needs from it).
"""

from __future__ import annotations

import selectors
import socket
import threading
from collections.abc import Callable

from urhil.controller.perception.cloud_codec import Cloud, CloudDecoder, CloudFormatError

RECV_SIZE = 1 << 20


class CloudClient:
    def __init__(self, host: str, port: int, reconnect_delay: float = 0.2,
                 connect_timeout: float = 1.0, on_cloud: Callable[[Cloud], None] | None = None) -> None:
        self.address = (host, port)
        self.on_cloud = on_cloud
        self.reconnect_delay = reconnect_delay
        self.connect_timeout = connect_timeout
        self._cond = threading.Condition()
        self._latest: Cloud | None = None
        self._taken = True  # the latest was handed out by take()
        self._last_seq: int | None = None
        self.received = 0
        self.dropped = 0
        self.overwritten = 0
        self.connects = 0
        self.format_errors = 0
        self.connected = False
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self._thread = threading.Thread(target=self._run, name="cloud-client", daemon=True)

    # -- caller side ------------------------------------------------------------------------
    def start(self) -> CloudClient:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self) -> CloudClient:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def latest(self) -> Cloud | None:
        """The newest cloud received (also if take() handed it out already)."""
        with self._cond:
            return self._latest

    def take(self) -> Cloud | None:
        """The newest cloud not handed out yet, or None."""
        with self._cond:
            if self._taken:
                return None
            self._taken = True
            return self._latest

    def wait(self, min_seq: int = 0, timeout: float = 5.0) -> Cloud | None:
        """Block until a cloud with sequence >= ``min_seq`` is there (None after ``timeout``)."""
        with self._cond:
            self._cond.wait_for(lambda: self._latest is not None and self._latest.seq >= min_seq,
                                timeout=timeout)
            c = self._latest
            return c if c is not None and c.seq >= min_seq else None

    def stats(self) -> dict:
        with self._cond:
            return {"received": self.received, "dropped": self.dropped, "overwritten": self.overwritten,
                    "connects": self.connects, "format_errors": self.format_errors,
                    "connected": self.connected,
                    "last_seq": None if self._latest is None else self._latest.seq}

    # -- the thread ------------------------------------------------------------------------
    def _publish(self, c: Cloud) -> None:
        if self.on_cloud is not None:
            self.on_cloud(c)
        with self._cond:
            if self._last_seq is not None and c.seq > self._last_seq + 1:
                self.dropped += c.seq - self._last_seq - 1
            self._last_seq = c.seq
            if not self._taken:
                self.overwritten += 1
            self._latest, self._taken = c, False
            self.received += 1
            self._cond.notify_all()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                sock = socket.create_connection(self.address, timeout=self.connect_timeout)
            except OSError:
                self._stop.wait(self.reconnect_delay)
                continue
            with self._cond:
                self.connects += 1
                self.connected = True
            try:
                self._read(sock)
            finally:
                sock.close()
                with self._cond:
                    self.connected = False
            self._stop.wait(self.reconnect_delay)

    def _read(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        decoder = CloudDecoder()
        with selectors.DefaultSelector() as sel:
            sel.register(sock, selectors.EVENT_READ)
            sel.register(self._wake_r, selectors.EVENT_READ)
            while not self._stop.is_set():
                for key, _ in sel.select():
                    if key.fileobj is self._wake_r:
                        return
                    try:
                        data = sock.recv(RECV_SIZE)
                    except (BlockingIOError, InterruptedError):
                        continue
                    except OSError:
                        return
                    if not data:
                        return
                    try:
                        clouds = decoder.feed(data)
                    except CloudFormatError as e:
                        for c in e.clouds:
                            self._publish(c)
                        with self._cond:
                            self.format_errors += 1
                        return
                    for c in clouds:
                        self._publish(c)
