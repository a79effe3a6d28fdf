"""Primary interface client (port 30001): state and messages in, URScript out.

A daemon thread receives packages: the version message (first package) sets ``version``, each
robot state replaces ``state``, every robot message is appended to ``messages`` (bounded) and
handed to ``on_message``. ``send_program_and_wait_started`` sends a ``def`` program and waits for
the key message PROGRAM_XXX_STARTED carrying its name; a runtime exception or an error code of
level VIOLATION or worse that arrives meanwhile raises ``ProgramError``.
"""

from __future__ import annotations

import logging
import socket
import threading
from collections import deque
from collections.abc import Callable

from urhil.controller.driver._tcp import close_quietly, open_tcp
from urhil.controller.driver.primary_codec import (
    ErrorCode,
    KeyMessage,
    Message,
    OtherPackage,
    PrimarySession,
    ProtocolError,
    RobotState,
    RuntimeException,
    State,
    VersionMessage,
    encode_script,
    program_name,
)
from urhil.models.ports import PORTS
from urhil.models.primary import PROGRAM_STARTED, PROGRAM_STOPPED
from urhil.models.ur_enums import ReportLevel

log = logging.getLogger(__name__)

PRIMARY_PORT = PORTS["primary"]
VIOLATION = ReportLevel.VIOLATION  # error-code report level


class PrimaryError(Exception):
    pass


class ProgramError(PrimaryError):
    def __init__(self, name: str, message: Message | None, reason: str) -> None:
        self.name, self.message = name, message
        super().__init__(f"program {name!r}: {reason}")


class PrimaryClient:
    def __init__(self, host: str, port: int = PRIMARY_PORT, timeout: float = 5.0,
                 on_message: Callable[[Message], None] | None = None,
                 on_state: Callable[[RobotState], None] | None = None, history: int = 1000) -> None:
        self.host, self.port, self.timeout = host, port, timeout
        self.on_message, self.on_state = on_message, on_state
        self.version: VersionMessage | None = None
        self.state: RobotState | None = None
        self.states = 0
        self.messages: deque[tuple[int, Message]] = deque(maxlen=history)  # (sequence number, message)
        self._seq = 0
        self._sock: socket.socket | None = None
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._closing = False

    # -- lifecycle --------------------------------------------------------------------------------------

    def connect(self, wait_version: bool = True) -> PrimaryClient:
        self.close()
        self._closing = False
        self._sock = open_tcp(self.host, self.port, self.timeout)
        self._sock.settimeout(None)
        self.version = None
        self._thread = threading.Thread(target=self._run, args=(self._sock,), name=f"primary-{self.host}",
                                        daemon=True)
        self._thread.start()
        if wait_version:
            self.wait_for(lambda: self.version is not None, self.timeout, "version message")
        return self

    def close(self) -> None:
        self._closing = True
        sock, self._sock = self._sock, None
        close_quietly(sock)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        self._thread = None

    @property
    def connected(self) -> bool:
        return self._sock is not None and self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> PrimaryClient:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self, sock: socket.socket) -> None:
        session = PrimarySession()
        try:
            while True:
                data = sock.recv(65536)
                if not data:
                    break
                for ev in session.receive_data(data):
                    self._event(ev)
                if session.state is State.CLOSED:
                    break
        except OSError as e:
            if not self._closing:
                log.warning("primary %s: %s", self.host, e)
        finally:
            with self._cond:
                if self._sock is sock:
                    close_quietly(sock)
                    self._sock = None
                self._cond.notify_all()

    def _event(self, ev: object) -> None:
        if isinstance(ev, RobotState):
            with self._cond:
                self.state = ev
                self.states += 1
                self._cond.notify_all()
            if self.on_state:
                self.on_state(ev)
        elif isinstance(ev, ProtocolError | OtherPackage):
            if isinstance(ev, ProtocolError):
                log.warning("primary %s: %s", self.host, ev.reason)
        else:
            with self._cond:
                if isinstance(ev, VersionMessage):
                    self.version = ev
                self._seq += 1
                self.messages.append((self._seq, ev))  # type: ignore[arg-type]
                self._cond.notify_all()
            if self.on_message:
                self.on_message(ev)  # type: ignore[arg-type]

    # -- waiting --------------------------------------------------------------------------------------

    @property
    def message_seq(self) -> int:
        """Sequence number of the newest message (pass it as ``since`` to wait for newer ones)."""
        return self._seq

    def wait_for(self, pred: Callable[[], bool], timeout: float, what: str = "condition") -> None:
        with self._cond:
            if not self._cond.wait_for(pred, timeout):
                raise TimeoutError(f"primary {self.host}: no {what} within {timeout} s")

    def wait_message(self, pred: Callable[[Message], bool], since: int, timeout: float) -> Message:
        found: list[Message] = []

        def check() -> bool:
            for seq, m in self.messages:
                if seq > since and pred(m):
                    found.append(m)
                    return True
            return False

        self.wait_for(check, timeout, "matching message")
        return found[0]

    def wait_state(self, timeout: float = 1.0) -> RobotState:
        n = self.states
        self.wait_for(lambda: self.states > n, timeout, "robot state")
        assert self.state is not None
        return self.state

    # -- sending ----------------------------------------------------------------------------------------

    def _send(self, data: bytes) -> None:
        with self._send_lock:
            for attempt in (0, 1):
                try:
                    if self._sock is None:
                        self.connect(wait_version=False)
                    assert self._sock is not None
                    self._sock.sendall(data)
                    return
                except OSError:
                    if attempt:
                        raise
                    close_quietly(self._sock)
                    self._sock = None

    def send_script(self, text: str) -> None:
        self._send(encode_script(text))

    def send_program_and_wait_started(self, text: str, name: str | None = None,
                                      timeout: float = 2.0) -> KeyMessage:
        name = name or program_name(text)
        if name is None:
            raise ValueError("the text is not a def program; pass its name")
        since = self._seq
        self.send_script(text)

        def relevant(m: Message) -> bool:
            return ((isinstance(m, KeyMessage) and m.title == PROGRAM_STARTED and m.text == name)
                    or isinstance(m, RuntimeException)
                    or (isinstance(m, ErrorCode) and m.level >= VIOLATION))

        try:
            m = self.wait_message(relevant, since, timeout)
        except TimeoutError as e:
            raise ProgramError(name, None, f"not started within {timeout} s") from e
        if isinstance(m, KeyMessage):
            return m
        raise ProgramError(name, m, f"{type(m).__name__}: {getattr(m, 'text', '')}")

    def wait_program_stopped(self, name: str, since: int, timeout: float) -> KeyMessage:
        m = self.wait_message(lambda m: isinstance(m, KeyMessage) and m.title == PROGRAM_STOPPED
                              and m.text == name, since, timeout)
        assert isinstance(m, KeyMessage)
        return m


__all__ = ["PrimaryClient", "PrimaryError", "ProgramError", "PRIMARY_PORT"]
