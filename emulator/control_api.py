"""Loopback HTTP + JSON control endpoint of a running cell (the convention Toxiproxy users know).

Every request is executed on the cell's own thread at a cycle boundary (``Cell.call``), so it
sees and changes a consistent state. It binds loopback only; a non-loopback address is refused
unless ``allow_remote`` is given explicitly.

    GET  /status                          modes, joints and time of every arm
    GET  /arms/<arm>/trace?since=<t>      (time, q_actual) of every cycle since controller time t
         [&cycles=1][&cycle_from=<k>]     ... with the cell cycle of each (the cell's one time axis)
    POST /arms/<arm>/move    {"q": [6], "v": 1.05, "a": 1.4, "t": 0}   joint move (in-process API)
    POST /arms/<arm>/stop    {"decel": 8}
    POST /arms/<arm>/safety  {"event": "protective_stop" | "robot_estop" | "estop_release" | ...}
    POST /arms/<arm>/power   {"action": "on" | "off" | "brake_release"}
    POST /clock/grant        {"cycles": n}                          virtual clock only
    GET  /capture                         traffic capture: on/off and ring use per arm
    POST /capture/start      {"limit_bytes": n}                     log every connection's traffic
    POST /capture/stop
    POST /capture/dump       {"dir": path, "timebase": "wall"}      write <dir>/<arm>.pcap
    GET  /objects                         scene objects: kind, pose, whether moving
    POST /objects            {"name", "shape", "size", "pos", "rpy", "kinematic", "mass", "move"}
    POST /objects/<name>/move  {"pos", "rpy"} | {"velocity", "angular", "duration"}
                             | {"waypoints": [{"t", "pos", "rpy"}], "loop"}   (emulator.physics.objects)
    DELETE /objects/<name>
    GET  /sensors                         depth sensors: spec, endpoint, clouds, cost, clients
"""

from __future__ import annotations

import ipaddress
import json
import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import parse_qs, urlparse

from urhil.emulator.arm.modes import TIMER_EVENTS, Event
from urhil.emulator.clock import VirtualClock

TIMEOUT_S = 10.0
# Events a client may raise: not the machine's own timers, nor a controller boot (that is the
# controller_restart fault, which restarts the whole controller).
SAFETY_EVENTS = {e.name.lower(): e for e in Event if e not in (*TIMER_EVENTS, Event.CONTROLLER_BOOT)}


class ApiError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


class ControlServer:
    def __init__(self, cell, host: str = "127.0.0.1", port: int = 8474,
                 allow_remote: bool = False) -> None:
        if not allow_remote and not ipaddress.ip_address(host).is_loopback:
            raise ValueError(f"control endpoint: {host} is not loopback; pass allow_remote "
                             "explicitly to bind it")
        self.cell = cell
        api = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, fmt: str, *args: Any) -> None:  # quiet
                pass

            def _reply(self, status: int, body: Any) -> None:
                data = json.dumps(body).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def _handle(self, method: str) -> None:
                try:
                    length = int(self.headers.get("Content-Length") or 0)
                    raw = self.rfile.read(length) if length else b""
                    try:
                        body = json.loads(raw) if raw else {}
                    except json.JSONDecodeError:
                        raise ApiError(400, "body is not JSON") from None
                    if not isinstance(body, dict):
                        raise ApiError(400, "body must be a JSON object")
                    self._reply(200, api.dispatch(method, self.path, body))
                except ApiError as e:
                    self._reply(e.status, {"error": str(e)})
                except Exception as e:
                    self._reply(500, {"error": f"{type(e).__name__}: {e}"})

            def do_GET(self) -> None:
                self._handle("GET")

            def do_POST(self) -> None:
                self._handle("POST")

            def do_DELETE(self) -> None:
                self._handle("DELETE")

        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        host_, port_ = self.httpd.server_address[:2]
        self.address = (host_ if isinstance(host_, str) else host_.decode(), int(port_))
        self._thread = threading.Thread(target=self.httpd.serve_forever, args=(0.05,), name="urhil-control",
                                        daemon=True)

    @property
    def url(self) -> str:
        return f"http://{self.address[0]}:{self.address[1]}"

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    # ----------------------------------------------------------------------------------------
    def _on_cell(self, fn):
        return self.cell.call(fn).result(timeout=TIMEOUT_S)

    def _arm(self, name: str):
        arm = self.cell.arms.get(name)
        if arm is None:
            raise ApiError(404, f"no arm {name!r}; arms: {sorted(self.cell.arms)}")
        return arm

    def dispatch(self, method: str, path: str, body: dict) -> Any:
        url = urlparse(path)
        parts = [p for p in url.path.split("/") if p]
        query = {k: v[-1] for k, v in parse_qs(url.query).items()}
        head = parts[0] if parts else ""
        if head == "arms" and len(parts) == 3:
            arm = self._arm(parts[1])
            verb = _ARM_VERBS.get((method, parts[2]))
            if verb is not None:
                return verb(self, arm, body, query)
        elif head == "faults":
            return self._faults(method, parts, body, query)
        elif head == "capture":
            return self._capture(method, parts[1:], body)
        elif head == "objects":
            return self._objects(method, parts[1:], body)
        elif method == "GET" and parts == ["status"]:
            return self._on_cell(self.cell.status_summary)
        elif method == "GET" and parts == ["sensors"]:
            return {"sensors": self.cell.sensor_summary()}
        elif method == "POST" and parts == ["clock", "grant"]:
            return self._grant(body)
        raise ApiError(404, f"no such endpoint: {method} {url.path}")

    # -- /arms/<name>/<verb> -----------------------------------------------------------------
    def _trace(self, arm, body: dict, query: dict) -> Any:
        since = float(query.get("since", 0.0))
        first = int(query.get("cycle_from", 0))
        trace = self._on_cell(lambda: self.cell.trace(arm.name, since, cycles=True, cycle_from=first))
        if query.get("cycles") in ("1", "true"):
            return {"trace": [[t, list(q), k] for t, q, k in trace]}
        return {"trace": [[t, list(q)] for t, q, _ in trace]}

    def _move(self, arm, body: dict, query: dict) -> Any:
        q = body.get("q")
        if not isinstance(q, list) or len(q) != 6:
            raise ApiError(400, "move needs q: a list of 6 joint angles")
        v, a, t = float(body.get("v", 1.05)), float(body.get("a", 1.4)), float(body.get("t", 0.0))
        self._on_cell(lambda: arm.move_joints([float(x) for x in q], v=v, a=a, t=t))
        return {"ok": True}

    def _stop(self, arm, body: dict, query: dict) -> Any:
        decel = float(body.get("decel", 8.0))
        self._on_cell(lambda: arm.stop_motion(decel))
        return {"ok": True}

    def _safety(self, arm, body: dict, query: dict) -> Any:
        event = SAFETY_EVENTS.get(str(body.get("event", "")).lower())
        if event is None:
            raise ApiError(400, f"unknown safety event {body.get('event')!r}; one of "
                                f"{sorted(SAFETY_EVENTS)}")
        notices = self._on_cell(lambda: arm.event(event))
        return {"notices": [repr(n) for n in notices]}

    def _power(self, arm, body: dict, query: dict) -> Any:
        action = {"on": arm.power_on, "off": arm.power_off,
                  "brake_release": arm.brake_release}.get(str(body.get("action")))
        if action is None:
            raise ApiError(400, "power action is one of on, off, brake_release")
        self._on_cell(action)
        return {"ok": True}

    # -- the cell ------------------------------------------------------------------------------
    def _faults(self, method: str, parts: list[str], body: dict, query: dict) -> Any:
        try:
            return self._on_cell(lambda: self.cell.faults.api(method, parts, body, query))
        except LookupError as e:
            raise ApiError(404, str(e)) from None
        except ValueError as e:
            raise ApiError(400, str(e)) from None

    def _grant(self, body: dict) -> Any:
        clock = self.cell.clock
        if not isinstance(clock, VirtualClock):
            raise ApiError(409, "the cell runs on the real-time clock")
        clock.grant(int(body.get("cycles", 1)))
        return {"ok": True}

    def _objects(self, method: str, parts: list[str], body: dict) -> Any:
        from urhil.emulator.physics.objects import object_from_dict

        try:
            if method == "GET" and not parts:
                return {"objects": self.cell.list_objects()}
            if method == "POST" and not parts:
                obj, move = object_from_dict(body)
                if obj.name in {o.name for o in self.cell.physics.objects}:
                    raise ApiError(409, f"an object named {obj.name!r} exists already")
                return {"object": self.cell.add_object(obj, move)}
            if method == "POST" and len(parts) == 2 and parts[1] == "move":
                return {"object": self.cell.move_object(parts[0], body)}
            if method == "DELETE" and len(parts) == 1:
                self.cell.remove_object(parts[0])
                return {"ok": True}
        except KeyError as e:
            raise ApiError(404, str(e.args[0]) if e.args else "no such object") from None
        except (ValueError, TypeError) as e:
            raise ApiError(400, str(e)) from None
        raise ApiError(404, f"no such endpoint: {method} /objects/{'/'.join(parts)}")

    def _capture(self, method: str, parts: list[str], body: dict) -> Any:
        cap = self.cell.capture
        if method == "GET" and not parts:
            return {"enabled": cap.enabled, "directory": cap.directory, "arms": cap.stats()}
        if method == "POST" and parts == ["start"]:
            kw = {"limit_bytes": int(body["limit_bytes"])} if "limit_bytes" in body else {}
            cap.start(**kw)
            return {"ok": True}
        if method == "POST" and parts == ["stop"]:
            cap.stop()
            return {"ok": True}
        if method == "POST" and parts == ["dump"]:
            directory = body.get("dir") or cap.directory
            if not isinstance(directory, str) or not directory:
                raise ApiError(400, "dump needs dir: a directory (the emulator was not started "
                                    "with --capture)")
            try:
                files = cap.dump(directory, timebase=str(body.get("timebase", "wall")))
            except ValueError as e:
                raise ApiError(400, str(e)) from None
            return {"files": {arm: str(p) for arm, p in files.items()}}
        raise ApiError(404, f"no such endpoint: {method} /capture/{'/'.join(parts)}")


_ARM_VERBS: dict[tuple[str, str], Callable[[ControlServer, Any, dict, dict], Any]] = {
    ("GET", "trace"): ControlServer._trace,
    ("POST", "move"): ControlServer._move,
    ("POST", "stop"): ControlServer._stop,
    ("POST", "safety"): ControlServer._safety,
    ("POST", "power"): ControlServer._power,
}
