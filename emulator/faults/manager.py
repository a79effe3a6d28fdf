"""The fault manager: specs in, effects on pipes, listeners, arms and clocks out, and a log.

Theory of operation
-------------------
One manager per cell (or per fault proxy). It owns the fault list, the campaign seed and the
fault log, and it stands between the transport and the host:

* ``pipe(arm, channel)`` makes the ``FaultPipe`` of every new connection (and of every program
  socket the interpreter opens, channel ``socket:<name>``) and attaches the network faults that
  are active for it.
* ``on_cycle()`` runs at the start of every cycle, before the network is polled: it sets the
  pipes' clock to the cell time of the cycle, advances clock drifts, then steps every fault's
  ``Schedule`` (``schedule.py``); an injection or clearance acts at once and is logged with the
  cycle, the cell time and each arm's controller time.
* ``between_cycles()`` releases bytes that fall due before the next cycle starts (sub-cycle
  latency, phase offsets) at their own moment of the real-time clock; on the virtual clock it
  releases them in order without waiting.

Every fault's randomness comes from its own ``random.Random``, seeded from the campaign seed and
the fault's number (or the spec's ``seed``), and further per connection from the pipe's number,
so a campaign replays exactly on the virtual clock. All mutation happens on the host's loop
thread; the public methods marshal themselves there (``host.call``).
"""

from __future__ import annotations

import builtins
import hashlib
import os
import random
import threading
import time
import weakref
from typing import Any

from urhil.emulator.faults import controller as ctl
from urhil.emulator.faults import schedule as sched
from urhil.emulator.faults import spec as specmod
from urhil.emulator.faults.framing import parse_framing
from urhil.emulator.faults.pipes import (
    Bandwidth,
    Counter,
    Drop,
    DropAll,
    Effect,
    FaultPipe,
    Latency,
    Slice,
    Stall,
    Stats,
)
from urhil.emulator.transport.pipe import CUT_FIN, CUT_RST, Pipe

NS = 1_000_000_000


def derive_seed(*parts: int | str) -> int:
    h = hashlib.blake2b(":".join(str(p) for p in parts).encode(), digest_size=8)
    return int.from_bytes(h.digest(), "big")


class _Clock:
    __slots__ = ("now_ns",)

    def __init__(self) -> None:
        self.now_ns = 0


class Fault:
    def __init__(self, fid: str, number: int, spec: specmod.Spec, seed: int, added_ns: int) -> None:
        self.id = fid
        self.number = number
        self.spec = spec
        self.seed = seed
        duration = spec.duration
        if spec.kind == "controller_restart":
            duration = spec.params["delay"]
        self.schedule = sched.Schedule(added_ns, spec.at, spec.after, duration, spec.repeat_every,
                                       spec.repeat_count, spec.when is not None,
                                       spec.kind in specmod.ONE_SHOT)
        self.stats = Stats()
        self.memo: dict[str, dict[str, Any]] = {}  # per arm: what a clearance undoes
        self.fired = False  # nth_message reached / message seen (condition input)
        self.pulse = False  # a message condition matched since the last cycle

    @property
    def active(self) -> bool:
        return self.schedule.state is sched.S.ACTIVE


class _WatchedOutbox(list):
    """An arm's outbox that tells the manager about every robot message (message conditions)."""

    def __init__(self, items, arm: str, manager: FaultManager) -> None:
        super().__init__(items)
        self._arm = arm
        self._manager = manager

    def append(self, item) -> None:
        super().append(item)
        self._manager._on_message(self._arm, item.message)


class FaultManager:
    def __init__(self, cell=None, host=None, seed: int = 0) -> None:
        if host is None:
            from urhil.emulator.faults.hosts import CellHost

            host = CellHost(cell)
        self.cell = cell
        self.host = host
        self.seed = seed
        self.clock = _Clock()
        self.faults: dict[str, Fault] = {}
        self.log: list[dict[str, Any]] = []
        self._number = 0
        self._pipes: builtins.list[weakref.ref] = []
        self._pipe_number = 0
        self._timed = 0  # active faults whose releases fall between cycles
        self._listen_modes: dict[tuple[str, str], list[str]] = {}
        self._watching: set[str] = set()
        # Arms whose connections get the nominal Pipe, beyond the reach of any fault (to measure
        # the fault layer itself, e.g. bench/faults_overhead.py): URHIL_FAULTS_BYPASS=right,left
        self.bypass = {a for a in os.environ.get("URHIL_FAULTS_BYPASS", "").split(",") if a}

    # -- transport side -------------------------------------------------------------------
    def pipe(self, arm: str, channel: str, framing: str | None = None,
             aligned_out: bool | None = None) -> FaultPipe:
        """The pipe of a new connection of ``arm`` on ``channel`` (or ``socket:<name>``)."""
        if arm in self.bypass:
            return Pipe()  # type: ignore[return-value]
        if aligned_out is None:
            aligned_out = self.host.aligned_out
        p = FaultPipe(self.clock, arm, channel, framing, aligned_out=aligned_out)
        self._pipe_number += 1
        p.number = self._pipe_number
        if len(self._pipes) > 64:
            self._pipes = [r for r in self._pipes if r() is not None]
        self._pipes.append(weakref.ref(p))
        for f in self.faults.values():
            if f.spec.family == "net" and f.active and f.spec.matches(arm, channel):
                self._attach(f, p)
            self._attach_counters(f, p)
        modes = self._listen_modes.get((arm, channel), ())
        if "reset" in modes:
            p.cut = CUT_RST
        return p

    def connect_allowed(self, arm: str, channel: str) -> bool:
        """For outgoing program sockets: False while a refuse fault covers ``socket:<name>``."""
        return not any(m in ("refuse", "hang") for m in self._listen_modes.get((arm, channel), ())) and \
            not any(f.active and f.spec.kind == "refuse" and f.spec.matches(arm, channel)
                    and f.spec.params["mode"] != "reset" for f in self.faults.values())

    def live_pipes(self) -> builtins.list[FaultPipe]:
        return [p for r in self._pipes if (p := r()) is not None]

    # -- the loop -----------------------------------------------------------------------
    def on_cycle(self) -> None:
        now = self.host.now_ns()
        self.clock.now_ns = now
        if not self.faults:
            return
        for f in list(self.faults.values()):
            if f.spec.kind == "clock_drift" and f.active:
                self._drift(f)
            cond = self._condition(f)
            act = f.schedule.step(now, cond)
            if act == "inject":
                self._inject(f)
            elif act == "clear":
                self._clear(f, "schedule")
            f.pulse = False
            if f.schedule.state is sched.S.DONE:
                self._forget(f)

    def between_cycles(self, stop: threading.Event | None = None) -> None:
        """Release bytes due before the next cycle at their own time (sub-cycle faults).

        Called between two cycles (the cycle counter already names the next one). On the
        real-time clock it sleeps until each due time; on the virtual clock it does not wait."""
        if not self._timed:
            return
        next_start = self.host.now_ns()
        for _ in range(64):
            due = min((d for p in self.live_pipes() if (d := p.next_due()) is not None), default=None)
            if due is None or due >= next_start or due <= self.clock.now_ns:
                return
            if self.host.elapsed() is not None:
                if next_start - due < 200_000:
                    return  # the next cycle's poll releases it as soon
                while (wait := due / NS - self.host.elapsed()) > 0:
                    if stop is not None and stop.is_set():
                        return
                    if wait > 300e-6:
                        time.sleep(wait - 200e-6)  # the kernel oversleeps; spin the rest
            self.clock.now_ns = due
            self.host.release_held()

    # -- public API (any thread) --------------------------------------------------------
    def add(self, raw: dict[str, Any]) -> str:
        return self.host.call(lambda: self._add(raw))

    def clear(self, fid: str | None = None) -> builtins.list[str]:
        """Clear one fault (``fid``) or all (None or "all"); returns the ids cleared."""
        return self.host.call(lambda: self._clear_user(fid))

    def list(self) -> builtins.list[dict[str, Any]]:
        return self.host.call(lambda: [self._describe(f) for f in self.faults.values()])

    def get_log(self, since: int = 0) -> builtins.list[dict[str, Any]]:
        return self.host.call(lambda: [e for e in self.log if e["seq"] >= since])

    def api(self, method: str, parts: builtins.list[str], body: dict, query: dict) -> Any:
        """``/faults`` routes of the control endpoint (already on the loop thread)."""
        rest = tuple(parts[1:])
        route = self._routes.get((method, rest))
        if route is not None:
            return route(self, body, query)
        if rest and rest[0] in self.faults:
            fid = rest[0]
            if method == "GET" and len(rest) == 1:
                return self._describe(self.faults[fid])
            if (method, rest[1:]) in (("DELETE", ()), ("POST", ("clear",))):
                return {"cleared": self._clear_user(fid)}
        elif rest and rest[0] not in {r[0] for _, r in self._routes if r}:
            raise LookupError(f"no fault {rest[0]!r}")
        raise LookupError(f"no such endpoint: {method} /{'/'.join(parts)}")

    def _api_list(self, body: dict, query: dict) -> dict[str, Any]:
        return {"faults": [self._describe(f) for f in self.faults.values()], "seed": self.seed}

    def _api_add(self, body: dict, query: dict) -> dict[str, Any]:
        if "faults" in body and "kind" not in body:
            specs = body["faults"]
            if not isinstance(specs, builtins.list):
                raise ValueError("faults must be a list of fault specs")
            for s in specs:  # all or nothing
                specmod.parse(s, self.host.arm_names, self.host.controller)
            return {"ids": [self._add(s) for s in specs]}
        return {"id": self._add(body)}

    def _api_log(self, body: dict, query: dict) -> dict[str, Any]:
        since = int(query.get("since", 0))
        return {"log": [e for e in self.log if e["seq"] >= since]}

    def _api_connections(self, body: dict, query: dict) -> dict[str, Any]:
        return {"connections": [{"arm": p.arm, "channel": p.channel, "number": p.number}
                                for p in self.live_pipes() if not p.cut]}

    def _api_clear(self, body: dict, query: dict) -> dict[str, Any]:
        return {"cleared": self._clear_user(body.get("id"))}

    def _api_clear_all(self, body: dict, query: dict) -> dict[str, Any]:
        return {"cleared": self._clear_user(None)}

    def _api_seed(self, body: dict, query: dict) -> dict[str, Any]:
        s = body.get("seed")
        if not isinstance(s, int) or isinstance(s, bool):
            raise ValueError(f"seed must be an integer, got {s!r}")
        self.seed = s
        return {"seed": s}

    # (method, path below /faults) -> handler; /faults/<id> routes are in api()
    _routes: dict[tuple[str, tuple[str, ...]], Any] = {
        ("GET", ()): _api_list,
        ("POST", ()): _api_add,
        ("DELETE", ()): _api_clear_all,
        ("GET", ("log",)): _api_log,
        ("GET", ("connections",)): _api_connections,
        ("GET", ("kinds",)): lambda self, body, query: {"kinds": specmod.catalogue()},
        ("POST", ("clear",)): _api_clear,
        ("POST", ("seed",)): _api_seed,
    }

    # -- internals: adding and clearing -------------------------------------------------
    def _sync_clock(self) -> None:
        # Between cycles the host already names the next cycle: a fault added now acts from it.
        self.clock.now_ns = max(self.clock.now_ns, self.host.now_ns())

    def _add(self, raw: dict[str, Any]) -> str:
        spec = specmod.parse(raw, self.host.arm_names, self.host.controller)
        self._sync_clock()
        self._number += 1
        fid = f"f{self._number}"
        seed = spec.seed if spec.seed is not None else derive_seed(self.seed, self._number)
        f = Fault(fid, self._number, spec, seed, self.clock.now_ns)
        self.faults[fid] = f
        self._log(f, "add", {"spec": spec.raw, "seed": seed})
        if spec.when and "message" in spec.when:
            self._watch(spec.when["message"]["arm"])
        for p in self.live_pipes():
            self._attach_counters(f, p)
        # A fault due now acts at once (network faults on the very next byte); the rest wait
        # for their cycle.
        if spec.when is None and f.schedule.next_start <= self.clock.now_ns:
            if f.schedule.step(self.clock.now_ns, True) == "inject":
                self._inject(f)
                if spec.kind in specmod.ONE_SHOT and f.schedule.step(self.clock.now_ns, True) == "clear":
                    self._clear(f, "schedule")
                    self._forget(f)
        return fid

    def _clear_user(self, fid: str | None) -> builtins.list[str]:
        self._sync_clock()
        if fid in (None, "all", "*"):
            ids = list(self.faults)
        elif fid in self.faults:
            ids = [fid]
        else:
            raise LookupError(f"no fault {fid!r}; faults: {', '.join(self.faults) or 'none'}")
        for i in ids:
            f = self.faults[i]
            if f.schedule.clear():
                self._clear(f, "user")
            self._forget(f, "user")
        return ids

    def _forget(self, f: Fault, by: str = "schedule") -> None:
        if self.faults.pop(f.id, None) is None:
            return
        for p in self.live_pipes():
            p.to_arm.remove_counter(f.id)
            p.from_arm.remove_counter(f.id)
        self._log(f, "remove", {"by": by, "stats": f.stats.as_dict()})

    def _condition(self, f: Fault) -> bool:
        w = f.spec.when
        if w is None:
            return True
        (kind, c), = w.items()
        if kind == "nth_message":
            return f.fired
        if kind == "message":
            return f.pulse
        return sched.evaluate(w, self.host.status(c["arm"]), False)

    def _fire(self, f: Fault) -> None:
        """An nth_message counter reached n: network faults start on this very message."""
        f.fired = True
        if f.spec.family == "net" and f.id in self.faults and \
                f.schedule.step(self.clock.now_ns, True) == "inject":
            self._inject(f)

    def _on_message(self, arm: str, message) -> None:
        text = " ".join(str(getattr(message, a, "")) for a in ("title", "text"))
        for f in self.faults.values():
            w = f.spec.when
            if w and "message" in w and w["message"]["arm"] == arm and w["message"]["contains"] in text:
                f.pulse = True

    def _watch(self, arm: str) -> None:
        if arm in self._watching or not self.host.controller:
            return
        a = self.host.arm(arm)
        a.outbox = _WatchedOutbox(a.outbox, arm, self)
        self._watching.add(arm)

    # -- internals: effects -------------------------------------------------------------
    def _inject(self, f: Fault) -> None:
        s = f.spec
        if s.kind == "disconnect":
            detail = self._cut_matching(s, CUT_RST if s.params["mode"] == "rst" else CUT_FIN)
        elif s.family == "net":
            detail = self._attach_matching(f)
        elif s.family == "listen":
            detail = self._listen_spec(s, True)
        elif s.kind == "controller_restart":
            detail = self._restart(s)
        elif s.family == "ctl":
            detail = self._controller_faults(f, ctl.inject)
        else:
            detail = self._clock_inject(f)
        self._log(f, "inject", detail)

    def _clear(self, f: Fault, by: str) -> None:
        s = f.spec
        detail: dict[str, Any] = {"by": by}
        if s.kind == "disconnect":
            pass  # a cut connection stays cut
        elif s.family == "net":
            self._detach(f)
        elif s.family == "listen":
            self._listen_spec(s, False)
        elif s.kind == "controller_restart":
            for arm in s.arms:
                for ch in self.host.listening_channels(arm):
                    self._listen(arm, ch, "refuse", False)
            detail["ports"] = "back"
        elif s.family == "ctl":
            detail.update(self._controller_faults(f, ctl.clear))
        else:
            detail.update(self._clock_clear(f))
        self._log(f, "clear", detail)

    # network
    def _cut_matching(self, s: specmod.Spec, cut: int) -> dict[str, Any]:
        n = 0
        for p in self.live_pipes():
            if s.matches(p.arm, p.channel) and not p.cut:
                p.cut = cut
                n += 1
        return {"connections": n}

    def _attach_matching(self, f: Fault) -> dict[str, Any]:
        n = 0
        for p in self.live_pipes():
            if f.spec.matches(p.arm, p.channel):
                self._attach(f, p)
                n += 1
        if f.spec.kind in specmod.TIMED:
            self._timed += 1
        return {"connections": n}

    def _detach(self, f: Fault) -> None:
        for p in self.live_pipes():
            p.to_arm.detach(f.id)
            p.from_arm.detach(f.id)
        if f.spec.kind in specmod.TIMED:
            self._timed -= 1

    def _listen_spec(self, s: specmod.Spec, on: bool) -> dict[str, Any]:
        for arm in s.arms:
            for ch in s.channels:
                if not ch.endswith("*"):
                    self._listen(arm, ch, s.params["mode"], on)
        return {}

    # controllers
    def _restart(self, s: specmod.Spec) -> dict[str, Any]:
        """Connections cut, ports refused until the fault clears, the controller booted again."""
        cut = CUT_RST if s.params["mode"] == "rst" else CUT_FIN
        for arm in s.arms:
            for p in self.live_pipes():
                if p.arm == arm and not p.cut:
                    p.cut = cut
            for ch in self.host.listening_channels(arm):
                self._listen(arm, ch, "refuse", True)
            self.host.restart_arm(arm, max(0.0, 60.0 - s.params["delay"]))
        return {}

    def _controller_faults(self, f: Fault, act) -> dict[str, Any]:
        """``act`` (controller.inject or controller.clear) on every arm of the fault."""
        detail = {}
        for arm in f.spec.arms:
            d = act(f.spec.kind, self.host.arm(arm), f.spec.params, f.memo.setdefault(arm, {}))
            if d:
                detail[arm] = d
        return detail

    # clocks (the memo holds one entry per arm, beside a condition's "_counter")
    def _clock_inject(self, f: Fault) -> dict[str, Any]:
        s = f.spec
        for arm in s.arms:
            if s.kind == "clock_offset":
                ticks = round(s.params["seconds"] * NS / self.host.step_ns(arm))
                self.host.shift_arm_ticks(arm, ticks)
                f.memo[arm] = {"ticks": ticks}
            else:  # clock_drift: applied cycle by cycle (_drift)
                f.memo[arm] = {"start": self.host.arm_tick(arm), "applied": 0}
        if s.kind == "clock_offset":
            return {"ticks": {a: f.memo[a]["ticks"] for a in s.arms}}
        return {}

    def _clock_clear(self, f: Fault) -> dict[str, Any]:
        detail = {}
        for arm in f.spec.arms:
            m = f.memo.pop(arm, None)
            if m is None:
                continue
            if f.spec.kind == "clock_offset":
                self.host.shift_arm_ticks(arm, -m["ticks"])
            else:
                self.host.shift_arm_ticks(arm, -m["applied"])
                detail[arm] = {"ticks_undone": m["applied"]}
        return detail

    def _drift(self, f: Fault) -> None:
        ppm = f.spec.params["ppm"]
        for arm in f.spec.arms:
            m = f.memo[arm]
            n = self.host.arm_tick(arm) - m["start"]
            want = (n * round(ppm * 1000)) // 1_000_000_000  # floor, exact integer arithmetic
            if want != m["applied"]:
                self.host.shift_arm_ticks(arm, want - m["applied"])
                m["applied"] = want

    def _attach(self, f: Fault, p: FaultPipe) -> None:
        s = f.spec
        pn = getattr(p, "number", 0)
        for lane in p.lanes(s.direction):
            if any(e.fault_id == f.id for e in lane.effects):
                continue
            if s.framing and p.channel.startswith("socket:") and lane.idle:
                lane.framer = parse_framing(s.framing)
                lane.track = lane.framer.tracks
            rng = random.Random(derive_seed(f.seed, pn, "in" if lane is p.to_arm else "out"))
            prm = s.params
            e: Effect
            if s.kind == "latency":
                e = Latency(f.id, f.stats, s.types, round(prm["delay"] * NS), round(prm["jitter"] * NS),
                            prm["distribution"], rng)
            elif s.kind == "phase_offset":
                e = Latency(f.id, f.stats, s.types, round(prm["fraction"] * self.host.step_ns(p.arm)), 0,
                            "uniform", rng)
            elif s.kind == "drop":
                e = Drop(f.id, f.stats, s.types, prm, rng)
            elif s.kind == "half_open":
                e = DropAll(f.id, f.stats, s.types)
            elif s.kind == "stall":
                e = Stall(f.id, f.stats, s.types)
            elif s.kind == "bandwidth":
                e = Bandwidth(f.id, f.stats, s.types, prm["rate"])
            elif s.kind == "slice":
                e = Slice(f.id, f.stats, s.types, prm["size"], prm["variation"], round(prm["delay"] * NS), rng)
            else:
                continue
            lane.attach(e)

    def _attach_counters(self, f: Fault, p: FaultPipe) -> None:
        w = f.spec.when
        if not w or "nth_message" not in w:
            return
        c = w["nth_message"]
        if p.arm != c["arm"] or p.channel != c["channel"] or f.fired:
            return
        lane = p.to_arm if c["direction"] == "to_arm" else p.from_arm
        shared = f.memo.setdefault("_counter", {"seen": 0})

        def fire(f=f, shared=shared) -> None:
            shared["seen"] += 1  # counted over all connections of the channel
            if shared["seen"] == c["n"]:
                self._fire(f)

        lane.add_counter(Counter(f.id, fire))

    def _listen(self, arm: str, channel: str, mode: str, on: bool) -> None:
        modes = self._listen_modes.setdefault((arm, channel), [])
        if on:
            modes.append(mode)
        elif mode in modes:
            modes.remove(mode)
        want = "refuse" if "refuse" in modes else "hang" if "hang" in modes else None
        if not channel.startswith("socket:"):
            self.host.set_listening(arm, channel, want)

    # -- internals: reporting -----------------------------------------------------------
    def _log(self, f: Fault, event: str, detail: dict[str, Any]) -> None:
        s = f.spec
        entry: dict[str, Any] = {
            "seq": len(self.log), "id": f.id, "kind": s.kind, "event": event,
            "arms": list(s.arms), "cycle": self.host.cycle(), "time": self.clock.now_ns / NS,
            "arm_time": {a: self.host.arm_time(a) for a in s.arms},
        }
        if s.family in ("net", "listen"):
            entry["channels"] = list(s.channels)
            entry["direction"] = s.direction
        if s.name:
            entry["name"] = s.name
        if detail:
            entry["detail"] = detail
        self.log.append(entry)

    def _describe(self, f: Fault) -> dict[str, Any]:
        return {"id": f.id, "kind": f.spec.kind, "spec": f.spec.raw, "state": f.schedule.state.value,
                "occurrences": f.schedule.occurrences, "seed": f.seed, "stats": f.stats.as_dict()}
