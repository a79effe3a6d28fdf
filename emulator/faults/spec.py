"""Fault specs: plain JSON-able dicts, validated into ``Spec`` with clear errors.

A spec names a ``kind``, where it acts and when; every other key is a parameter of the kind::

    {"kind": "latency", "arm": "left", "channel": "rtde", "direction": "from_arm",
     "delay": 0.02, "jitter": 0.005, "distribution": "normal",
     "after": 1.0, "duration": 2.0}

Where: ``arm`` (a name, or "*" for all; required when the cell has more than one arm),
``channel`` (one or a list of dashboard, primary, secondary, realtime, rtde, primary_ro,
secondary_ro, realtime_ro, socket:<name>, socket:*, or "*"), ``direction`` (to_arm, from_arm,
both; network kinds only), ``types`` (RTDE package letters or primary package types the fault
is limited to), ``framing`` (program sockets: raw, line, fixed:<bytes>).

When (all on the cell's clock, seconds): ``at`` (cell time), ``after`` (delay from adding),
``duration`` (then cleared), ``repeat`` ({"every": s, "count": n}), ``when`` (a condition of the
cell, see ``schedule``). ``seed`` overrides the seed derived from the campaign seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from urhil.models.ports import ALIASES, CHANNELS

DIRECTIONS = ("to_arm", "from_arm", "both")

COMMON = {"kind", "arm", "channel", "direction", "types", "framing", "at", "after", "duration",
          "repeat", "when", "seed", "name"}

_num = (int, float)


def _p(default: Any, kind: type | tuple = _num, lo: float | None = None, hi: float | None = None,
       choices: tuple | None = None, doc: str = "") -> dict[str, Any]:
    return {"default": default, "type": kind, "lo": lo, "hi": hi, "choices": choices, "doc": doc}


# kind -> (family, parameters). family: "net" acts in pipes, "listen" on listeners,
# "ctl" on the arm's controller (through the one safety state machine), "clock" on its time.
KINDS: dict[str, tuple[str, dict[str, dict[str, Any]]]] = {
    "latency": ("net", {
        "delay": _p(0.0, lo=0, hi=60, doc="s, fixed part"),
        "jitter": _p(0.0, lo=0, hi=60, doc="s, spread of the distribution"),
        "distribution": _p("uniform", str, choices=("uniform", "normal", "pareto", "exponential"),
                           doc="uniform: delay +- jitter; normal: sigma = jitter; pareto, exponential:"
                               " mean extra delay = jitter"),
    }),
    "drop": ("net", {
        "model": _p("bernoulli", str, choices=("bernoulli", "gilbert_elliott", "periodic")),
        "p": _p(0.0, lo=0, hi=1, doc="bernoulli: loss probability; gilbert_elliott: P(good->bad)"),
        "r": _p(1.0, lo=0, hi=1, doc="gilbert_elliott: P(bad->good)"),
        "loss_good": _p(0.0, lo=0, hi=1, doc="gilbert_elliott: loss probability in the good state"),
        "loss_bad": _p(1.0, lo=0, hi=1, doc="gilbert_elliott: loss probability in the bad state"),
        "every": _p(0, int, lo=0, doc="periodic: a burst every this many messages"),
        "burst": _p(1, int, lo=1, doc="periodic: messages lost per burst"),
    }),
    "stall": ("net", {}),
    "half_open": ("net", {}),
    "disconnect": ("net", {"mode": _p("fin", str, choices=("fin", "rst"))}),
    "slice": ("net", {
        "size": _p(1, int, lo=1, doc="bytes, mean segment size"),
        "variation": _p(0, int, lo=0, doc="bytes, segments are size +- variation"),
        "delay": _p(0.0, lo=0, hi=1, doc="s between segments"),
    }),
    "bandwidth": ("net", {"rate": _p(None, lo=1, doc="bytes/s")}),
    "phase_offset": ("net", {"fraction": _p(None, lo=0, hi=0.999999,
                                            doc="of the arm's cycle: its outputs go out this much later")}),
    "refuse": ("listen", {"mode": _p("refuse", str, choices=("refuse", "reset", "hang"),
                                     doc="refuse: nothing listens (ECONNREFUSED); reset: accepted, then"
                                         " RST; hang: never accepted")}),
    "protective_stop": ("ctl", {"code": _p(153, int), "argument": _p(0, int),
                                "text": _p("", str)}),
    "safeguard_stop": ("ctl", {"auto_reset": _p(True, bool, doc="reset when the fault clears")}),
    "robot_estop": ("ctl", {"release_on_clear": _p(True, bool)}),
    "system_estop": ("ctl", {"release_on_clear": _p(True, bool)}),
    "violation": ("ctl", {}),
    "fault": ("ctl", {}),
    "power_loss": ("ctl", {"code": _p(0, int, doc="error code sent with it (0: none)"),
                           "text": _p("Robot power lost", str)}),
    "runtime_exception": ("ctl", {"text": _p("urhil: injected runtime exception", str),
                                  "line": _p(1, int, lo=0), "column": _p(1, int, lo=0)}),
    "program_halt": ("ctl", {}),
    "speed_slider": ("ctl", {"fraction": _p(None, lo=0, hi=1)}),
    "reduced_mode": ("ctl", {}),
    "popup": ("ctl", {"title": _p("urhil", str), "text": _p("injected popup", str),
                      "blocking": _p(True, bool), "warning": _p(False, bool), "error": _p(False, bool)}),
    "controller_restart": ("ctl", {"delay": _p(3.0, lo=0, hi=600, doc="s until the ports are back"),
                                   "mode": _p("fin", str, choices=("fin", "rst"))}),
    "clock_offset": ("clock", {"seconds": _p(None, lo=-1e6, hi=1e6)}),
    "clock_drift": ("clock", {"ppm": _p(None, lo=-1e5, hi=1e5)}),
}

ONE_SHOT = {"disconnect", "protective_stop", "violation", "fault", "power_loss", "runtime_exception",
            "program_halt"}


@dataclass
class Spec:
    kind: str
    family: str
    arms: tuple[str, ...]
    channels: tuple[str, ...]  # concrete channels, or "socket:*"
    direction: str
    params: dict[str, Any]
    types: frozenset | None = None
    framing: str | None = None
    at: float | None = None
    after: float | None = None
    duration: float | None = None
    repeat_every: float | None = None
    repeat_count: int | None = None  # None: forever
    when: dict | None = None
    seed: int | None = None
    name: str | None = None
    raw: dict = field(default_factory=dict)

    def matches(self, arm: str, channel: str) -> bool:
        if arm not in self.arms:
            return False
        return channel in self.channels or (channel.startswith("socket:") and "socket:*" in self.channels)


def _number(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, _num) or not math.isfinite(v):
        raise ValueError(f"{what} must be a number, got {v!r}")
    return float(v)


def _param(kind: str, name: str, rule: dict[str, Any], v: Any) -> Any:
    t = rule["type"]
    what = f"{kind}: {name}"
    if t is str:
        if not isinstance(v, str):
            raise ValueError(f"{what} must be a string, got {v!r}")
        if rule["choices"] and v not in rule["choices"]:
            raise ValueError(f"{what} must be one of {', '.join(rule['choices'])}, got {v!r}")
        return v
    if t is bool:
        if not isinstance(v, bool):
            raise ValueError(f"{what} must be true or false, got {v!r}")
        return v
    x = _number(v, what)
    if t is int:
        if x != int(x):
            raise ValueError(f"{what} must be an integer, got {v!r}")
        x = int(x)
    if rule["lo"] is not None and x < rule["lo"]:
        raise ValueError(f"{what} must be >= {rule['lo']}, got {v!r}")
    if rule["hi"] is not None and x > rule["hi"]:
        raise ValueError(f"{what} must be <= {rule['hi']}, got {v!r}")
    return x


def _channels(v: Any, family: str) -> tuple[str, ...]:
    if v is None or v == "*":
        if family == "net" or family == "listen":
            return CHANNELS + ("socket:*",)
        return ()
    items = v if isinstance(v, list) else [v]
    out = []
    for c in items:
        if not isinstance(c, str):
            raise ValueError(f"channel must be a string or a list of strings, got {c!r}")
        c = ALIASES.get(c, c)
        if c == "*":
            out += [*CHANNELS, "socket:*"]
        elif c in CHANNELS or (c.startswith("socket:") and len(c) > 7):
            out.append(c)
        else:
            raise ValueError(f"unknown channel {c!r}; one of {', '.join(CHANNELS)}, socket:<name>, "
                             "socket:*, *")
    return tuple(dict.fromkeys(out))


def parse(raw: Any, arm_names: list[str], controller: bool = True) -> Spec:  # noqa: C901 - to split (#11)
    """Validate ``raw``; ``ValueError`` with a message a user can act on."""
    if not isinstance(raw, dict):
        raise ValueError("a fault spec is a JSON object")
    kind = raw.get("kind")
    if kind not in KINDS:
        raise ValueError(f"unknown fault kind {kind!r}; one of {', '.join(sorted(KINDS))}")
    family, rules = KINDS[kind]
    if family in ("ctl", "clock") and not controller:
        raise ValueError(f"{kind} acts on a controller: not available through the proxy")
    unknown = set(raw) - COMMON - set(rules)
    if unknown:
        raise ValueError(f"{kind}: unknown parameter(s) {', '.join(sorted(unknown))}; "
                         f"{kind} takes {', '.join(sorted(rules)) or 'no parameters'}")
    params = {}
    for name, rule in rules.items():
        if name in raw:
            params[name] = _param(kind, name, rule, raw[name])
        elif rule["default"] is None:
            raise ValueError(f"{kind}: parameter {name!r} is required")
        else:
            params[name] = rule["default"]
    arm = raw.get("arm")
    if arm is None:
        if len(arm_names) != 1:
            raise ValueError(f"{kind}: say which arm (one of {', '.join(arm_names)}, or '*')")
        arms = tuple(arm_names)
    elif arm == "*":
        arms = tuple(arm_names)
    else:
        items = arm if isinstance(arm, list) else [arm]
        for a in items:
            if a not in arm_names:
                raise ValueError(f"{kind}: no arm {a!r}; arms: {', '.join(arm_names)}")
        arms = tuple(items)
    if family in ("ctl", "clock") and "channel" in raw:
        raise ValueError(f"{kind} acts on the controller, not on a channel")
    channels = _channels(raw.get("channel"), family)
    direction = raw.get("direction", "both")
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")
    if kind == "phase_offset":
        direction = "from_arm"
    types = raw.get("types")
    if types is not None:
        if not isinstance(types, list) or not all(isinstance(t, (str, int)) and not isinstance(t, bool)
                                                  for t in types):
            raise ValueError("types must be a list of RTDE package letters or primary package types")
        types = frozenset(types)
    framing = raw.get("framing")
    if framing is not None:
        from urhil.emulator.faults.framing import parse_framing

        if not isinstance(framing, str):
            raise ValueError("framing must be a string")
        parse_framing(framing)
    spec = Spec(kind=kind, family=family, arms=arms, channels=channels, direction=direction,
                params=params, types=types, framing=framing, raw=dict(raw))
    for key in ("at", "after", "duration"):
        if raw.get(key) is not None:
            x = _number(raw[key], key)
            if x < 0:
                raise ValueError(f"{key} must be >= 0, got {raw[key]!r}")
            setattr(spec, key, x)
    rep = raw.get("repeat")
    if rep is not None:
        if not isinstance(rep, dict) or set(rep) - {"every", "count"} or "every" not in rep:
            raise ValueError('repeat is {"every": seconds, "count": n (optional)}')
        spec.repeat_every = _number(rep["every"], "repeat.every")
        if spec.repeat_every <= 0:
            raise ValueError("repeat.every must be > 0")
        if rep.get("count") is not None:
            c = _number(rep["count"], "repeat.count")
            if c < 1 or c != int(c):
                raise ValueError("repeat.count must be a positive integer")
            spec.repeat_count = int(c)
        if spec.duration is not None and spec.duration >= spec.repeat_every:
            raise ValueError("duration must be shorter than repeat.every")
    if raw.get("when") is not None:
        from urhil.emulator.faults.schedule import check_condition

        spec.when = check_condition(raw["when"], arm_names, arms[0] if len(arms) == 1 else None)
    if raw.get("seed") is not None:
        s = raw["seed"]
        if isinstance(s, bool) or not isinstance(s, int):
            raise ValueError(f"seed must be an integer, got {s!r}")
        spec.seed = s
    if raw.get("name") is not None:
        spec.name = str(raw["name"])
    return spec


def catalogue() -> dict[str, Any]:
    """Kinds and their parameters, for ``GET /faults/kinds`` and ``urhil fault kinds``."""
    out = {}
    for kind, (family, rules) in KINDS.items():
        out[kind] = {"family": family, "one_shot": kind in ONE_SHOT,
                     "params": {n: {"default": r["default"], "doc": r["doc"],
                                    **({"choices": list(r["choices"])} if r["choices"] else {})}
                                for n, r in rules.items()}}
    return out
