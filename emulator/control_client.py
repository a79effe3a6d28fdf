"""A small client for a running cell's control endpoint (see ``control_api``)."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from typing import Any


class ControlError(RuntimeError):
    pass


class ControlClient:
    def __init__(self, url: str, timeout: float = 10.0) -> None:
        self.url = url.rstrip("/")
        self.timeout = timeout

    def _req(self, method: str, path: str, body: dict | None = None) -> Any:
        data = json.dumps(body).encode() if body is not None else None
        req = urllib.request.Request(self.url + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                return json.loads(r.read())
        except urllib.error.HTTPError as e:
            try:
                msg = json.loads(e.read()).get("error", str(e))
            except Exception:
                msg = str(e)
            raise ControlError(f"{method} {path}: {e.code} {msg}") from None

    def status(self) -> dict:
        return self._req("GET", "/status")

    def move(self, arm: str, q, v: float = 1.05, a: float = 1.4, t: float = 0.0) -> None:
        self._req("POST", f"/arms/{arm}/move", {"q": list(q), "v": v, "a": a, "t": t})

    def stop(self, arm: str, decel: float = 8.0) -> None:
        self._req("POST", f"/arms/{arm}/stop", {"decel": decel})

    def safety(self, arm: str, event: str) -> list[str]:
        return self._req("POST", f"/arms/{arm}/safety", {"event": event})["notices"]

    def power(self, arm: str, action: str) -> None:
        self._req("POST", f"/arms/{arm}/power", {"action": action})

    def trace(self, arm: str, since: float = 0.0, cycles: bool = False, cycle_from: int = 0) -> list[tuple]:
        """(controller time, q) of every cycle since controller time ``since`` and cell cycle
        ``cycle_from``; ``cycles``: (t, q, cell cycle)."""
        url = f"/arms/{arm}/trace?since={since!r}&cycle_from={cycle_from}"
        if cycles:
            return [tuple(e) for e in self._req("GET", url + "&cycles=1")["trace"]]
        return [(t, q) for t, q in self._req("GET", url)["trace"]]

    def grant(self, cycles: int) -> None:
        self._req("POST", "/clock/grant", {"cycles": cycles})

    # -- faults (see emulator.faults) ---------------------------------------------------------
    def add_fault(self, spec: dict | None = None, **kw: Any) -> str:
        """Add a fault; ``spec`` and/or keywords, e.g. ``add_fault(kind="latency", arm="left",
        channel="rtde", delay=0.02)``. Returns its id."""
        return self._req("POST", "/faults", {**(spec or {}), **kw})["id"]

    def add_faults(self, specs: list[dict]) -> list[str]:
        """Several faults at once, all or none."""
        return self._req("POST", "/faults", {"faults": list(specs)})["ids"]

    def faults(self) -> list[dict]:
        return self._req("GET", "/faults")["faults"]

    def clear_faults(self, fault_id: str | None = None) -> list[str]:
        """Clear one fault or, without an id, all of them."""
        body = {} if fault_id is None else {"id": fault_id}
        return self._req("POST", "/faults/clear", body)["cleared"]

    def fault_log(self, since: int = 0) -> list[dict]:
        return self._req("GET", f"/faults/log?since={int(since)}")["log"]

    def fault_kinds(self) -> dict:
        return self._req("GET", "/faults/kinds")["kinds"]

    def set_fault_seed(self, seed: int) -> None:
        self._req("POST", "/faults/seed", {"seed": int(seed)})

    def fault_connections(self) -> list[dict]:
        """Live connections (pipes) of the cell: arm, channel and a number that grows per connection."""
        return self._req("GET", "/faults/connections")["connections"]

    # -- scene objects and sensors (see emulator.physics.objects) ------------------------------
    def add_object(self, name: str, shape: str, size, pos, **kw: Any) -> dict:
        """Add a scene object, e.g. ``add_object("crate", "box", [0.1] * 3, [0, 0.5, 0.1],
        kinematic=True, move={"velocity": [0.1, 0, 0]})``."""
        body = {"name": name, "shape": shape, "size": list(size), "pos": list(pos), **kw}
        return self._req("POST", "/objects", body)["object"]

    def move_object(self, name: str, **move: Any) -> dict:
        """``pos=[...]`` (and ``rpy``), ``velocity=[...]`` (``angular``, ``duration``) or
        ``waypoints=[{"t": s, "pos": [...]}, ...]`` (``loop``)."""
        return self._req("POST", f"/objects/{name}/move", move)["object"]

    def remove_object(self, name: str) -> None:
        self._req("DELETE", f"/objects/{name}")

    def objects(self) -> list[dict]:
        return self._req("GET", "/objects")["objects"]

    def sensors(self) -> list[dict]:
        return self._req("GET", "/sensors")["sensors"]
