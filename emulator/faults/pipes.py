"""``FaultPipe``: a connection's two lanes, where network faults act on whole messages.

Theory of operation
-------------------
A pipe has two ``Lane``s: ``to_arm`` (client -> controller, the transport's *inbound*) and
``from_arm`` (*outbound*). A lane with no fault attached is *idle* and hands bytes straight on
(one attribute test); streams that arrive in arbitrary chunks are still *tracked* (message
boundaries followed, nothing copied) so a fault that starts mid-stream starts on a boundary.

A busy lane splits bytes into messages (``framing``), then runs each message through its
effects in the order the faults were added. An effect either drops the message or pushes its
release time ``due`` later (latency, jitter, bandwidth, phase); a stall holds the whole lane;
a slicer cuts released messages into segments that go out as separate writes. The lane is a
FIFO, as TCP is: a message is never released before the one ahead of it. Time is the host's
clock (``now_ns``: the cell's controller time on the cell, the monotonic clock on the proxy),
so on the virtual clock a campaign replays byte for byte.

Clearing a fault detaches its effects; held bytes are released at once and a lane with nothing
held and no effect goes back to idle, i.e. exact nominal behaviour.
"""

from __future__ import annotations

import collections
import random
from typing import Any, Protocol

from urhil.emulator.faults import framing as fr
from urhil.emulator.transport.pipe import CUT_NONE, Pipe

QUEUE_LIMIT = 8 * 1024 * 1024  # bytes held per lane; beyond it new messages are dropped (counted)


class Clock(Protocol):
    now_ns: int


class Stats:
    __slots__ = ("messages", "dropped", "delayed", "bytes")

    def __init__(self) -> None:
        self.messages = self.dropped = self.delayed = self.bytes = 0

    def as_dict(self) -> dict[str, int]:
        return {"messages": self.messages, "dropped": self.dropped, "delayed": self.delayed,
                "bytes": self.bytes}


# -- effects -----------------------------------------------------------------------------------
class Effect:
    """One fault's action on one lane. ``apply`` returns the new release time, or None: drop."""

    holds = False
    slices = False

    def __init__(self, fault_id: str, stats: Stats, types: frozenset | None) -> None:
        self.fault_id = fault_id
        self.stats = stats
        self.types = types

    def apply(self, msg: bytes, due: int, now: int) -> int | None:
        return due


class Latency(Effect):
    def __init__(self, fault_id: str, stats: Stats, types: frozenset | None, delay_ns: int,
                 jitter_ns: int, distribution: str, rng: random.Random) -> None:
        super().__init__(fault_id, stats, types)
        self.delay_ns, self.jitter_ns, self.dist, self.rng = delay_ns, jitter_ns, distribution, rng

    def apply(self, msg: bytes, due: int, now: int) -> int | None:
        d = self.delay_ns
        j = self.jitter_ns
        if j:
            r = self.rng
            if self.dist == "uniform":
                d += round(r.uniform(-j, j))
            elif self.dist == "normal":
                d += round(r.gauss(0.0, j))
            elif self.dist == "exponential":
                d += round(r.expovariate(1.0 / j))
            else:  # pareto, shape 3: mean extra delay = jitter
                d += round((r.paretovariate(3.0) - 1.0) * 2.0 * j)
        self.stats.delayed += 1
        return due + max(d, 0)


class Drop(Effect):
    def __init__(self, fault_id: str, stats: Stats, types: frozenset | None, params: dict[str, Any],
                 rng: random.Random) -> None:
        super().__init__(fault_id, stats, types)
        self.p = params
        self.model = params["model"]
        self.rng = rng
        self.bad = False  # Gilbert-Elliott state
        self.n = 0  # periodic: messages seen

    def apply(self, msg: bytes, due: int, now: int) -> int | None:
        p = self.p
        if self.model == "bernoulli":
            lost = self.rng.random() < p["p"]
        elif self.model == "gilbert_elliott":
            r = self.rng
            if self.bad:
                if r.random() < p["r"]:
                    self.bad = False
            elif r.random() < p["p"]:
                self.bad = True
            lost = r.random() < (p["loss_bad"] if self.bad else p["loss_good"])
        else:
            every = p["every"]
            lost = every > 0 and self.n % every < p["burst"]
            self.n += 1
        if lost:
            self.stats.dropped += 1
            return None
        return due


class DropAll(Effect):
    """Half-open: the controller goes silent and ignores the client, the socket stays open."""

    def apply(self, msg: bytes, due: int, now: int) -> int | None:
        self.stats.dropped += 1
        return None


class Stall(Effect):
    holds = True


class Bandwidth(Effect):
    def __init__(self, fault_id: str, stats: Stats, types: frozenset | None, rate: float) -> None:
        super().__init__(fault_id, stats, types)
        self.ns_per_byte = 1e9 / rate
        self.free_at = 0

    def apply(self, msg: bytes, due: int, now: int) -> int | None:
        start = max(due, self.free_at)
        self.free_at = start + round(len(msg) * self.ns_per_byte)
        if self.free_at > due:
            self.stats.delayed += 1
        return self.free_at


class Slice(Effect):
    slices = True

    def __init__(self, fault_id: str, stats: Stats, types: frozenset | None, size: int, variation: int,
                 delay_ns: int, rng: random.Random) -> None:
        super().__init__(fault_id, stats, types)
        self.size, self.variation, self.delay_ns, self.rng = size, variation, delay_ns, rng

    def segments(self, msg: bytes) -> list[bytes]:
        out, i, n = [], 0, len(msg)
        v = self.variation
        while i < n:
            k = self.size + (self.rng.randint(-v, v) if v else 0)
            k = max(1, k)
            out.append(msg[i:i + k])
            i += k
        return out


class Counter:
    """``nth_message`` condition: ``count`` is called once per message of the lane."""

    def __init__(self, fault_id: str, count) -> None:
        self.fault_id = fault_id
        self.count = count


# -- lanes and pipes ---------------------------------------------------------------------------
class Lane:
    def __init__(self, clock: Clock, framer: fr.Framer, track: bool) -> None:
        self.clock = clock
        self.framer = framer
        self.track = track and framer.tracks
        self.effects: tuple[Effect, ...] = ()
        self.counters: list[Counter] = []
        self.queue: collections.deque[list] = collections.deque()  # [due_ns, bytes]
        self.queued_bytes = 0
        self.last_due = 0
        self.holds = 0
        self.slicer: Slice | None = None
        self.idle = True
        self.overflow = 0

    def _refresh(self) -> None:
        self.idle = not (self.effects or self.counters or self.queue or self.holds
                         or not self.framer.at_boundary())

    # -- faults come and go
    def attach(self, e: Effect) -> None:
        self.effects += (e,)
        if e.holds:
            self.holds += 1
        if e.slices:
            self.slicer = e  # type: ignore[assignment]
        self.idle = False

    def detach(self, fault_id: str) -> None:
        gone = [e for e in self.effects if e.fault_id == fault_id]
        if not gone:
            return
        self.effects = tuple(e for e in self.effects if e.fault_id != fault_id)
        for e in gone:
            if e.holds:
                self.holds -= 1
            if e is self.slicer:
                self.slicer = next((x for x in self.effects if x.slices), None)  # type: ignore[assignment]
        now = self.clock.now_ns
        for item in self.queue:  # what a cleared fault held goes out now
            if item[0] > now:
                item[0] = now
        self.last_due = min(self.last_due, now)
        self._refresh()

    def add_counter(self, c: Counter) -> None:
        self.counters.append(c)
        self.idle = False

    def remove_counter(self, fault_id: str) -> None:
        self.counters = [c for c in self.counters if c.fault_id != fault_id]
        self._refresh()

    # -- bytes
    def push(self, data: bytes) -> bytes:
        if self.idle:
            if self.track:
                self.framer.track(data)
            return data
        now = self.clock.now_ns
        framer = self.framer
        out: list[bytes] = []
        q = self.queue
        for m in framer.split(data):
            for c in self.counters:
                c.count()
            due = now
            lost = False
            for e in self.effects:
                if e.types is not None and framer.kind(m) not in e.types:
                    continue
                e.stats.messages += 1
                e.stats.bytes += len(m)
                d = e.apply(m, due, now)
                if d is None:
                    lost = True
                    break
                due = d
            if lost:
                continue
            if due <= now and not q and not self.holds and self.slicer is None:
                out.append(m)
            else:
                self._enqueue(m, due)
        if not (self.effects or self.counters or q or self.holds) and framer.at_boundary():
            self.idle = True
        return out[0] if len(out) == 1 else b"".join(out)

    def _enqueue(self, m: bytes, due: int) -> None:
        if self.queued_bytes + len(m) > QUEUE_LIMIT:
            self.overflow += 1
            return
        due = max(due, self.last_due)
        s = self.slicer
        if s is None:
            self.queue.append([due, m])
        else:
            for seg in s.segments(m):
                self.queue.append([due, seg])
                due += s.delay_ns
        self.last_due = due
        self.queued_bytes += len(m)

    def release(self) -> bytes:
        q = self.queue
        if not q or self.holds:
            return b""
        now = self.clock.now_ns
        if q[0][0] > now:
            return b""
        if self.slicer is not None:  # one segment per call: one socket write each
            seg = q.popleft()[1]
            self.queued_bytes -= len(seg)
        else:
            parts = []
            while q and q[0][0] <= now:
                parts.append(q.popleft()[1])
            seg = parts[0] if len(parts) == 1 else b"".join(parts)
            self.queued_bytes -= len(seg)
        if not q:
            self.queued_bytes = 0
            self._refresh()
        return seg

    def next_due(self) -> int | None:
        return self.queue[0][0] if self.queue and not self.holds else None


class FaultPipe(Pipe):
    """The pipe of one connection (or one program socket) of one arm and channel."""

    def __init__(self, clock: Clock, arm: str, channel: str, framing: str | None = None,
                 aligned_out: bool = True) -> None:
        self.arm = arm
        self.channel = channel
        self.number = 0  # the manager numbers pipes in creation order (per-connection seeds)
        self.cut = CUT_NONE
        # Controller -> client bytes come one whole message per write on the cell (no tracking);
        # on the proxy they arrive in arbitrary chunks, like the client's.
        self.to_arm = Lane(clock, fr.for_channel(channel, True, framing), track=True)
        self.from_arm = Lane(clock, fr.for_channel(channel, False, framing), track=not aligned_out)

    def lanes(self, direction: str) -> tuple[Lane, ...]:
        if direction == "to_arm":
            return (self.to_arm,)
        if direction == "from_arm":
            return (self.from_arm,)
        return (self.to_arm, self.from_arm)

    def inbound(self, data: bytes) -> bytes:
        lane = self.to_arm
        if lane.idle:
            if lane.track:
                lane.framer.track(data)
            return data
        return lane.push(data)

    def outbound(self, data: bytes) -> bytes:
        lane = self.from_arm
        if lane.idle:
            if lane.track:
                lane.framer.track(data)
            return data
        return lane.push(data)

    def release_inbound(self) -> bytes:
        return self.to_arm.release() if self.to_arm.queue else b""

    def release_outbound(self) -> bytes:
        return self.from_arm.release() if self.from_arm.queue else b""

    def has_pending(self) -> bool:
        return bool(self.cut or self.to_arm.queue or self.from_arm.queue)

    def next_due(self) -> int | None:
        a, b = self.to_arm.next_due(), self.from_arm.next_due()
        return b if a is None else a if b is None else min(a, b)
