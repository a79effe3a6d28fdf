"""ur_rtde's RTDEControlInterface in a child process of its own, one per arm.

Why a process: ur_rtde 1.6.5's control interface cannot be retired safely in-process once its
RTDE link has dropped. Its receive thread then reconnects by itself, and keeps reconnecting and
re-uploading its script every ~0.2 s, never settling (seen against the emulator: ``Reconnecting...``
five times a second, ``isProgramRunning`` flapping). Each reconnect starts a new receive thread
and resets the stop flag, so ``disconnect()`` races it and was seen to crash the whole process
(SIGSEGV in ``disconnect`` under load, twice in CI). Killing a child process is race-free: its
sockets close with it. It also keeps ur_rtde's GIL-holding waits (a re-upload: 100-170 ms) out
of the controller's process.

Protocol: calls go over a socket pair as ``(method, args)`` and come back as ``(ok, value)``;
servo targets are streamed (their answers collected by later calls); a call left unanswered past
its timeout kills the child. A thread in the child publishes ``isConnected`` and
``isProgramRunning`` (and counts the link's drops) into shared memory every ``STATUS_PERIOD``
s, so the supervisor reads them every cycle without a round trip. A dead child
(crashed or killed) makes every call raise ``RuntimeError``, as a failed ur_rtde call does.
"""

from __future__ import annotations

import mmap
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

STATUS_PERIOD = 0.001  # s between the child's status updates
CALL_TIMEOUT = 15.0  # s: no ur_rtde call we make takes this long (servoStop: ~0.2 s, upload: ~0.2 s)
STATUS = struct.Struct("<BBxxi")  # connected, program running, link drops


def _serve(conn: Connection, host: str, status: mmap.mmap) -> None:  # pragma: no cover - child process
    import rtde_control

    try:
        ctrl = rtde_control.RTDEControlInterface(host)
    except Exception as e:
        conn.send((False, f"{type(e).__name__}: {e}"))
        return
    conn.send((True, None))
    stop = threading.Event()

    def publish() -> None:
        was, drops = False, 0
        while not stop.is_set():
            try:
                up, running = bool(ctrl.isConnected()), bool(ctrl.isProgramRunning())
            except Exception:
                up = running = False
            drops += was and not up
            was = up
            status[:STATUS.size] = STATUS.pack(up, running, drops)  # one copy: pack_into zeroes first
            time.sleep(STATUS_PERIOD)

    threading.Thread(target=publish, daemon=True).start()
    while True:
        try:
            name, args = conn.recv()
        except EOFError:  # the parent is gone
            break
        try:
            conn.send((True, getattr(ctrl, name)(*args)))
        except Exception as e:
            conn.send((False, f"{type(e).__name__}: {e}"))
    stop.set()


class ControlProcess:
    """A ur_rtde RTDEControlInterface to ``host``, served by a child process (see the module doc).

    The child is ``python -m urhil.controller.hal.urrtde_control`` (not multiprocessing: its spawn would
    re-import the caller's main module), linked by a socket pair, its status in a shared mapping."""

    def __init__(self, host: str, timeout: float = 30.0) -> None:
        fd, path = tempfile.mkstemp(prefix="urhil-urrtde-")
        try:
            os.ftruncate(fd, STATUS.size)
            self._status = mmap.mmap(fd, STATUS.size)
        finally:
            os.close(fd)
        ours, theirs = socket.socketpair()
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "urhil.controller.hal.urrtde_control", host,
                                           str(theirs.fileno()), path], pass_fds=(theirs.fileno(),))
        finally:
            theirs.close()
        self._conn = Connection(ours.detach())
        self._lock = threading.Lock()
        self._pending = 0  # streamed calls not answered yet
        try:
            self._answer("RTDEControlInterface", timeout)
        except RuntimeError:
            self.kill()
            raise
        finally:
            os.unlink(path)  # both have it mapped by now (or the child is gone)

    def _ended(self) -> RuntimeError:
        return RuntimeError(f"ur_rtde control process ended (exit code {self._proc.poll()})")

    def _answer(self, what: str, timeout: float) -> Any:
        try:
            if not self._conn.poll(timeout):  # wedged: a late answer would be taken for the next call's
                self.kill()
                raise RuntimeError(f"ur_rtde {what}: no answer from the control process in {timeout} s")
            ok, value = self._conn.recv()
        except (EOFError, OSError) as e:
            raise self._ended() from e
        if not ok:
            raise RuntimeError(value)
        return value

    def call(self, name: str, *args: Any, timeout: float = CALL_TIMEOUT) -> Any:
        with self._lock:
            self._collect(timeout)  # the answers of the streamed calls first
            try:
                self._conn.send((name, args))
            except OSError as e:
                raise self._ended() from e
            return self._answer(name, timeout)

    def stream(self, name: str, *args: Any) -> None:
        """Send a call without waiting for its answer (a servo target each cycle: a round trip
        to the child would delay the other arm's target by a scheduling slice on a busy host).
        Answers are collected by the next calls; a failed one raises there."""
        with self._lock:
            self._collect(0.0)
            try:
                self._conn.send((name, args))
            except OSError as e:
                raise self._ended() from e
            self._pending += 1

    def _collect(self, timeout: float) -> None:
        """Read the streamed calls' answers: all (timeout > 0: waiting for them) or those in."""
        failed = None
        while self._pending and (timeout > 0 or self._conn.poll(0)):
            self._pending -= 1
            try:
                value = self._answer("servo target", timeout if timeout > 0 else CALL_TIMEOUT)
            except RuntimeError as e:
                failed = str(e)
                continue
            if value is False:
                failed = "refused (script not running?)"
        if failed is not None:
            raise RuntimeError(f"ur_rtde streamed call: {failed}")

    def _read_status(self) -> tuple[bool, bool, int]:
        up, running, drops = STATUS.unpack_from(self._status, 0)
        return bool(up), bool(running), drops

    # What the backend uses of RTDEControlInterface.
    def isConnected(self) -> bool:
        return self.alive and self._read_status()[0]

    def isProgramRunning(self) -> bool:
        return self.alive and self._read_status()[1]

    def servoStop(self, *args: Any) -> Any:
        return self.call("servoStop", *args)

    def stopScript(self) -> Any:
        return self.call("stopScript")

    def reuploadScript(self) -> Any:
        return self.call("reuploadScript")

    @property
    def drops(self) -> int:
        """How often its RTDE link dropped: after one, ur_rtde reconnects forever (module doc)."""
        return self._read_status()[2]

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    def kill(self) -> None:
        """End the interface at once: the child and its sockets go; never ur_rtde's disconnect()."""
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait(5.0)
        self._conn.close()

    def disconnect(self) -> None:
        self.kill()


def main(argv: list[str]) -> None:  # pragma: no cover - child process
    host, fd, path = argv
    with open(path, "r+b") as f:
        status = mmap.mmap(f.fileno(), STATUS.size)
    _serve(Connection(int(fd)), host, status)
    os._exit(0)  # never ur_rtde's destructor (its disconnect() is what races: module doc)


if __name__ == "__main__":  # pragma: no cover - child process
    main(sys.argv[1:])
