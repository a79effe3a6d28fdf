"""When a fault is active: time windows and conditions of the cell, on the cell's clock.

Theory of operation
-------------------
Every fault has one ``Schedule``, a small state machine stepped once per cycle with the cell
time ``now`` (integer ns, ``cycle * base period``) and whether its condition holds::

    WAITING --start time reached and condition holds--> ACTIVE      (inject)
    ACTIVE  --duration over--> IDLE (more repeats) | DONE           (clear)
    IDLE    --next repeat time and condition holds--> ACTIVE
    ACTIVE  --cleared by a user--> DONE

The start time is ``at`` (cell time) or ``after`` (from the moment the fault was added), else
at once. ``repeat.every`` starts the next occurrence one period after the previous one was due:
occurrences stay on their grid (start + k * every, each at the first cycle at or after it), and
one that could not start on time (its condition did not hold) skips the grid points it missed.
Conditions are read from the state the arms reported at the end of the previous cycle, so they
are evaluated before any arm moves in this one: a run replayed on the virtual clock fires on the
same cycle. A condition that holds re-arms only after it stopped holding (it fires when the
shoulder *passes* an angle, not on every cycle beyond it).

Conditions (``when``)::

    {"joint": {"arm": "left", "index": 1, "above": -1.2}}        or "below"
    {"tcp": {"arm": "left", "axis": "z", "below": 0.3}}           x, y, z of the TCP pose, m
    {"tcp_speed": {"arm": "left", "above": 0.25}}                 linear TCP speed, m/s
    {"message": {"arm": "left", "contains": "pick done"}}         a textmsg, label or key message
    {"mode": {"arm": "left", "safety": "PROTECTIVE_STOP"}}        or "robot": "RUNNING"
    {"nth_message": {"arm": "left", "channel": "rtde", "direction": "from_arm", "n": 100}}

``nth_message`` counts whole messages in the pipes of that channel from the moment the fault was
added; a network fault then acts from message n on (the pipe triggers it synchronously).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from typing import Any

from urhil.models.ports import ALIASES, CHANNELS
from urhil.models.ur_enums import RobotMode, SafetyMode


class S(enum.Enum):
    WAITING = "waiting"
    ACTIVE = "active"
    IDLE = "idle"
    DONE = "done"


# (state, input) -> next state; inputs: "start", "end", "last", "clear"
TRANSITIONS: dict[tuple[S, str], S] = {
    (S.WAITING, "start"): S.ACTIVE,
    (S.IDLE, "start"): S.ACTIVE,
    (S.ACTIVE, "end"): S.IDLE,
    (S.ACTIVE, "last"): S.DONE,
    (S.WAITING, "clear"): S.DONE,
    (S.IDLE, "clear"): S.DONE,
    (S.ACTIVE, "clear"): S.DONE,
}

NS = 1_000_000_000


class Schedule:
    def __init__(self, added_ns: int, at: float | None, after: float | None, duration: float | None,
                 every: float | None, count: int | None, conditional: bool, one_shot: bool) -> None:
        start = added_ns
        if at is not None:
            start = max(start, round(at * NS))
        if after is not None:
            start += round(after * NS)
        self.next_start = start
        self.duration_ns = None if duration is None else round(duration * NS)
        if one_shot and self.duration_ns is None:
            self.duration_ns = 0
        self.every_ns = None if every is None else max(1, round(every * NS))
        self.count = count
        self.conditional = conditional
        self.state = S.WAITING
        self.started_ns: int | None = None
        self.occurrences = 0
        self.armed = True  # a condition must stop holding before it fires again

    def _go(self, event: str) -> None:
        self.state = TRANSITIONS[(self.state, event)]

    def step(self, now: int, condition: bool) -> str | None:
        """Advance to ``now``; returns "inject", "clear" or None."""
        if self.state in (S.WAITING, S.IDLE):
            if not condition:
                self.armed = True
                return None
            if now < self.next_start or not self.armed:
                return None
            self._go("start")
            self.started_ns = now
            self.occurrences += 1
            self.armed = not self.conditional
            if self.every_ns is not None:
                self._next_on_grid(now)
            return "inject"
        if self.state is S.ACTIVE and self.duration_ns is not None:
            assert self.started_ns is not None
            if now >= self.started_ns + self.duration_ns:
                more = self.every_ns is not None and (self.count is None or self.occurrences < self.count)
                self._go("end" if more else "last")
                return "clear"
        if self.state is S.ACTIVE and not condition and self.conditional:
            self.armed = True  # conditions re-arm while the fault is still on
        return None

    def _next_on_grid(self, now: int) -> None:
        """The next start one period on; after a late start, the first grid point after ``now``
        (missed occurrences are skipped, not run in a burst)."""
        every = self.every_ns
        assert every is not None
        nxt = self.next_start + every
        if nxt <= now:
            nxt += (now - nxt) // every * every + every
        self.next_start = nxt

    def clear(self) -> bool:
        """A user clears it; True when it was active (a clearance to apply)."""
        was = self.state is S.ACTIVE
        if self.state is not S.DONE:
            self._go("clear")
        return was


# -- conditions --------------------------------------------------------------------------------
_AXES = {"x": 0, "y": 1, "z": 2}


def check_condition(raw: Any, arm_names: list[str], default_arm: str | None) -> dict:
    """Validate a ``when`` condition; returns it normalised (its arm filled in)."""
    if not isinstance(raw, dict) or len(raw) != 1:
        raise ValueError(f"when is one condition: {', '.join(_CONDITIONS)}; got {raw!r}")
    (kind, c), = raw.items()
    check = _CONDITIONS.get(kind)
    if check is None:
        raise ValueError(f"unknown condition when.{kind}; one of {', '.join(_CONDITIONS)}")
    if not isinstance(c, dict):
        raise ValueError(f"when.{kind} must be an object, got {c!r}")
    c = dict(c)
    arm = c.get("arm", default_arm)
    if arm is None and len(arm_names) == 1:
        arm = arm_names[0]
    if not isinstance(arm, str) or arm not in arm_names:
        raise ValueError(f"when.{kind}.arm: say which arm (one of {', '.join(arm_names)})")
    c["arm"] = arm
    check(c)
    return {kind: c}


def _threshold(kind: str, c: dict, extra: set[str]) -> None:
    """Exactly one finite bound, above or below, beside the arm and ``extra``."""
    keys = set(c) - {"arm"} - extra
    bounds = keys & {"above", "below"}
    if keys - {"above", "below"} or len(bounds) != 1:
        raise ValueError(f"when.{kind} takes exactly one of above / below"
                         + (f" and {', '.join(sorted(extra))}" if extra else "")
                         + f"; got {', '.join(sorted(set(c) - {'arm'})) or 'nothing'}")
    b = bounds.pop()
    v = c[b]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"when.{kind}.{b} must be a number, got {v!r}")


def _joint(c: dict) -> None:
    _threshold("joint", c, {"index"})
    i = c.get("index")
    if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i <= 5:
        raise ValueError(f"when.joint.index must be 0..5 (0 base, 1 shoulder, 2 elbow, 3-5 wrists), got {i!r}")


def _tcp(c: dict) -> None:
    _threshold("tcp", c, {"axis"})
    if c.get("axis") not in _AXES:
        raise ValueError(f"when.tcp.axis must be x, y or z, got {c.get('axis')!r}")


def _tcp_speed(c: dict) -> None:
    _threshold("tcp_speed", c, set())


def _message(c: dict) -> None:
    if not isinstance(c.get("contains"), str) or set(c) - {"arm", "contains"}:
        raise ValueError("when.message takes contains: a text")


def _mode(c: dict) -> None:
    keys = set(c) - {"arm"}
    if len(keys) != 1 or keys - {"safety", "robot"}:
        raise ValueError("when.mode takes safety: <SAFETY_MODE> or robot: <ROBOT_MODE>")
    (k,) = keys
    modes = SafetyMode if k == "safety" else RobotMode
    name = str(c[k]).upper()
    if name not in modes.__members__:
        raise ValueError(f"when.mode.{k}: unknown mode {c[k]!r}; one of {', '.join(modes.__members__)}")
    c[k] = name


def _nth_message(c: dict) -> None:
    extra = set(c) - {"arm", "channel", "direction", "n"}
    if extra:
        raise ValueError(f"when.nth_message takes arm, channel, direction, n; not {', '.join(sorted(extra))}")
    ch = c.get("channel")
    ch = ALIASES.get(ch, ch) if isinstance(ch, str) else ch
    if not isinstance(ch, str) or not (ch in CHANNELS or (ch.startswith("socket:") and len(ch) > 7)):
        raise ValueError(f"when.nth_message.channel must be a channel name, got {c.get('channel')!r}")
    c["channel"] = ch
    c.setdefault("direction", "from_arm")
    if c["direction"] not in ("to_arm", "from_arm"):
        raise ValueError(f"when.nth_message.direction must be to_arm or from_arm, got {c['direction']!r}")
    n = c.get("n")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f"when.nth_message.n must be a positive integer, got {n!r}")


# condition -> its validator (which may normalise it in place)
_CONDITIONS: dict[str, Callable[[dict], None]] = {
    "joint": _joint, "tcp": _tcp, "tcp_speed": _tcp_speed, "message": _message, "mode": _mode,
    "nth_message": _nth_message,
}


def evaluate(cond: dict, status, seen_text: bool) -> bool:
    """``status``: the arm's ArmStatus; ``seen_text``: a watched message matched this cycle."""
    (kind, c), = cond.items()
    if kind == "message":
        return seen_text
    if kind == "mode":
        if "safety" in c:
            return status.safety_mode.name == c["safety"]
        return status.robot_mode.name == c["robot"]
    if kind == "joint":
        v = status.q_actual[c["index"]]
    elif kind == "tcp":
        v = status.tcp_pose_actual[_AXES[c["axis"]]]
    elif kind == "tcp_speed":
        s = status.tcp_speed_actual
        v = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
    else:
        return False
    return v > c["above"] if "above" in c else v < c["below"]
