"""Fault specs: plain JSON-able dicts, validated into ``Spec`` with errors that name the field,
and the one textual grammar in which the command line and the console write them.

A spec names a ``kind``, where it acts and when; every other key is a parameter of the kind::

    {"kind": "latency", "arm": "left", "channel": "rtde", "direction": "from_arm",
     "delay": 0.02, "jitter": 0.005, "distribution": "normal",
     "after": 1.0, "duration": 2.0}

Where: ``arm`` (a name, a list of names, or "*" for all; required when the cell has more than
one arm), ``channel`` (one or a list of dashboard, primary, secondary, realtime, rtde,
primary_ro, secondary_ro, realtime_ro, socket:<name>, socket:*, or "*"; network kinds only),
``direction`` (to_arm, from_arm, both), ``types`` (RTDE package letters or primary package types
the fault is limited to), ``framing`` (program sockets: raw, line, fixed:<bytes>).

When (all on the cell's clock, seconds): ``at`` (cell time), ``after`` (delay from adding),
``duration`` (then cleared), ``repeat`` ({"every": s, "count": n}), ``when`` (a condition of the
cell, see ``schedule``). ``seed`` overrides the seed derived from the campaign seed; ``name``
labels the fault in the log. ``KINDS`` lists every kind with its parameters (``urhil fault kinds``).

Fault grammar
-------------
``urhil fault add`` and the console's ``add`` read one fault as words: its kind, then
``key=value`` for every other field of a spec (arm, channel, direction, types, framing, at,
after, duration, repeat, when, seed, name, and the kind's parameters, ``urhil fault kinds``)::

    latency arm=left channel=rtde direction=from_arm delay=0.02 jitter=0.005 after=1 duration=2
    drop arm=right channel=rtde channel=primary p=0.1 repeat.every=5 repeat.count=3
    protective_stop arm=left when.joint.index=1 when.joint.above=-1.2
    popup arm=right title=check 'text="true"' seed=7 name=ask        (text: the string true)

- A value is read as JSON when it parses (0.02, true, [1, 2], {"every": 5}) and as a plain
  string otherwise (left, fixed:8, *). A string that would parse is written quoted: "true".
- A dotted key sets a field inside an object: ``repeat.every=5`` is {"repeat": {"every": 5}},
  ``when.tcp.below=0.3`` is {"when": {"tcp": {"below": 0.3}}}.
- arm, channel and types may be given more than once: the values make a list. Any other field
  is given once.
- The kind may be left out when a base spec supplies it (``urhil fault add --json SPEC k=v``:
  the words override the spec's fields).

``parse_words`` reads the words into a spec; ``spec_words`` writes a spec back as words.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from urhil.emulator.faults.framing import parse_framing
from urhil.emulator.faults.schedule import check_condition
from urhil.models.ports import ALIASES, CHANNELS

DIRECTIONS = ("to_arm", "from_arm", "both")
WHERE = ("arm", "channel", "direction", "types", "framing")
WHEN = ("at", "after", "duration", "repeat", "when")
COMMON = frozenset(("kind", *WHERE, *WHEN, "seed", "name"))
LIST_KEYS = ("arm", "channel", "types")  # a word may give these more than once
OBJECT_KEYS = ("repeat", "when")  # fields a dotted word reaches into
# Times end up as integer nanoseconds on the cell's clock: keep them far inside int64.
MAX_SECONDS = 1e9
INT32 = (-(2 ** 31), 2 ** 31 - 1)  # codes, arguments, lines and columns go out as int32


@dataclass(frozen=True)
class Param:
    """A parameter of a kind: ``type`` is number, int, str or bool; a ``default`` of None means
    required; ``lo``/``hi`` bound numbers, ``choices`` strings."""

    default: Any
    type: str = "number"
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    doc: str = ""


@dataclass(frozen=True)
class Kind:
    """family: "net" acts in pipes, "listen" on listeners, "ctl" on the arm's controller (through
    the one safety state machine), "clock" on its time. ``one_shot``: acts once, then is done
    unless it has a duration. ``timed``: releases bytes between cycles (sub-cycle timing)."""

    family: str
    params: dict[str, Param] = field(default_factory=dict)
    one_shot: bool = False
    timed: bool = False


def _choice(default: str, *choices: str, doc: str = "") -> Param:
    return Param(default, "str", choices=(default, *choices), doc=doc)


KINDS: dict[str, Kind] = {
    "latency": Kind("net", {
        "delay": Param(0.0, lo=0, hi=60, doc="s, fixed part"),
        "jitter": Param(0.0, lo=0, hi=60, doc="s, spread of the distribution"),
        "distribution": _choice("uniform", "normal", "pareto", "exponential",
                                doc="uniform: delay +- jitter; normal: sigma = jitter; pareto, exponential:"
                                    " mean extra delay = jitter"),
    }, timed=True),
    "drop": Kind("net", {
        "model": _choice("bernoulli", "gilbert_elliott", "periodic"),
        "p": Param(0.0, lo=0, hi=1, doc="bernoulli: loss probability; gilbert_elliott: P(good->bad)"),
        "r": Param(1.0, lo=0, hi=1, doc="gilbert_elliott: P(bad->good)"),
        "loss_good": Param(0.0, lo=0, hi=1, doc="gilbert_elliott: loss probability in the good state"),
        "loss_bad": Param(1.0, lo=0, hi=1, doc="gilbert_elliott: loss probability in the bad state"),
        "every": Param(0, "int", lo=0, doc="periodic: a burst every this many messages"),
        "burst": Param(1, "int", lo=1, doc="periodic: messages lost per burst"),
    }),
    "stall": Kind("net"),
    "half_open": Kind("net"),
    "disconnect": Kind("net", {"mode": _choice("fin", "rst")}, one_shot=True),
    "slice": Kind("net", {
        "size": Param(1, "int", lo=1, doc="bytes, mean segment size"),
        "variation": Param(0, "int", lo=0, doc="bytes, segments are size +- variation"),
        "delay": Param(0.0, lo=0, hi=1, doc="s between segments"),
    }, timed=True),
    "bandwidth": Kind("net", {"rate": Param(None, lo=1, doc="bytes/s")}, timed=True),
    "phase_offset": Kind("net", {"fraction": Param(None, lo=0, hi=0.999999,
                                                   doc="of the arm's cycle: its outputs go out this much later")},
                         timed=True),
    "refuse": Kind("listen", {"mode": _choice("refuse", "reset", "hang",
                                              doc="refuse: nothing listens (ECONNREFUSED); reset: accepted,"
                                                  " then RST; hang: never accepted")}),
    "protective_stop": Kind("ctl", {"code": Param(153, "int", *INT32), "argument": Param(0, "int", *INT32),
                                    "text": Param("", "str")}, one_shot=True),
    "safeguard_stop": Kind("ctl", {"auto_reset": Param(True, "bool", doc="reset when the fault clears")}),
    "robot_estop": Kind("ctl", {"release_on_clear": Param(True, "bool")}),
    "system_estop": Kind("ctl", {"release_on_clear": Param(True, "bool")}),
    "violation": Kind("ctl", one_shot=True),
    "fault": Kind("ctl", one_shot=True),
    "power_loss": Kind("ctl", {"code": Param(0, "int", *INT32, doc="error code sent with it (0: none)"),
                               "text": Param("Robot power lost", "str")}, one_shot=True),
    "runtime_exception": Kind("ctl", {"text": Param("urhil: injected runtime exception", "str"),
                                      "line": Param(1, "int", 0, INT32[1]),
                                      "column": Param(1, "int", 0, INT32[1])}, one_shot=True),
    "program_halt": Kind("ctl", one_shot=True),
    "speed_slider": Kind("ctl", {"fraction": Param(None, lo=0, hi=1)}),
    "reduced_mode": Kind("ctl"),
    "popup": Kind("ctl", {"title": Param("urhil", "str"), "text": Param("injected popup", "str"),
                          "blocking": Param(True, "bool"), "warning": Param(False, "bool"),
                          "error": Param(False, "bool")}),
    "controller_restart": Kind("ctl", {"delay": Param(3.0, lo=0, hi=600, doc="s until the ports are back"),
                                       "mode": _choice("fin", "rst")}),
    "clock_offset": Kind("clock", {"seconds": Param(None, lo=-1e6, hi=1e6)}),
    "clock_drift": Kind("clock", {"ppm": Param(None, lo=-1e5, hi=1e5)}),
}

# Derived views of KINDS (never lists of their own).
ONE_SHOT = frozenset(k for k, v in KINDS.items() if v.one_shot)
TIMED = frozenset(k for k, v in KINDS.items() if v.timed)
NETWORK = frozenset(k for k, v in KINDS.items() if v.family in ("net", "listen"))  # the proxy's kinds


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
    raw: dict = field(default_factory=dict, compare=False)  # as given

    def matches(self, arm: str, channel: str) -> bool:
        if arm not in self.arms:
            return False
        return channel in self.channels or (channel.startswith("socket:") and "socket:*" in self.channels)

    def to_dict(self) -> dict[str, Any]:
        """The spec with every field explicit (defaults filled in); it parses back to this spec."""
        d: dict[str, Any] = {"kind": self.kind, "arm": list(self.arms)}
        if self.channels:
            d["channel"] = list(self.channels)
        d["direction"] = self.direction
        d.update(self.params)
        if self.types is not None:
            d["types"] = sorted(self.types, key=repr)
        for key in ("framing", "at", "after", "duration", "seed", "name"):
            if getattr(self, key) is not None:
                d[key] = getattr(self, key)
        if self.repeat_every is not None:
            d["repeat"] = {"every": self.repeat_every}
            if self.repeat_count is not None:
                d["repeat"]["count"] = self.repeat_count
        if self.when is not None:
            d["when"] = copy.deepcopy(self.when)
        return d


# -- validation: one function per concern -------------------------------------------------------
def parse(raw: Any, arm_names: list[str], controller: bool = True) -> Spec:
    """Validate ``raw``; ``ValueError`` with a message that names the field and what is wrong."""
    if not isinstance(raw, dict):
        raise ValueError("a fault spec is a JSON object")
    kind = _kind(raw.get("kind"), controller)
    k = KINDS[kind]
    unknown = set(raw) - COMMON - set(k.params)
    if unknown:
        raise ValueError(f"{kind}: unknown parameter(s) {', '.join(sorted(map(str, unknown)))}; "
                         f"{kind} takes {', '.join(sorted(k.params)) or 'no parameters'}")
    arms = _arms(kind, raw.get("arm"), arm_names)
    spec = Spec(kind=kind, family=k.family, arms=arms, params=_params(kind, k, raw),
                channels=_channels(kind, k.family, raw), direction=_direction(kind, raw.get("direction")),
                types=_types(raw.get("types")), framing=_framing(raw.get("framing")), raw=dict(raw))
    _timing(spec, raw)
    if raw.get("when") is not None:
        spec.when = check_condition(raw["when"], arm_names, arms[0] if len(arms) == 1 else None)
    spec.seed = _seed(raw.get("seed"))
    if raw.get("name") is not None:
        spec.name = str(raw["name"])
    return spec


def _kind(kind: Any, controller: bool) -> str:
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"unknown fault kind {kind!r}; one of {', '.join(sorted(KINDS))}")
    if KINDS[kind].family in ("ctl", "clock") and not controller:
        raise ValueError(f"{kind} acts on a controller: not available through the proxy")
    return kind


def _number(v: Any, what: str) -> float:
    if not isinstance(v, bool) and isinstance(v, (int, float)):
        try:
            x = float(v)
        except OverflowError:  # an integer beyond any float
            x = math.inf
        if math.isfinite(x):
            return x
    raise ValueError(f"{what} must be a number, got {v!r}")


def _params(kind: str, k: Kind, raw: dict) -> dict[str, Any]:
    out = {}
    for name, rule in k.params.items():
        if name in raw:
            out[name] = _param(f"{kind}: {name}", rule, raw[name])
        elif rule.default is None:
            raise ValueError(f"{kind}: parameter {name!r} is required")
        else:
            out[name] = rule.default
    return out


def _param(what: str, rule: Param, v: Any) -> Any:
    if rule.type == "str":
        if not isinstance(v, str):
            raise ValueError(f"{what} must be a string, got {v!r}")
        if rule.choices and v not in rule.choices:
            raise ValueError(f"{what} must be one of {', '.join(rule.choices)}, got {v!r}")
        return v
    if rule.type == "bool":
        if not isinstance(v, bool):
            raise ValueError(f"{what} must be true or false, got {v!r}")
        return v
    x: float | int = _number(v, what)
    if rule.type == "int":
        if x != int(x):
            raise ValueError(f"{what} must be an integer, got {v!r}")
        x = int(v)
    if rule.lo is not None and x < rule.lo:
        raise ValueError(f"{what} must be >= {rule.lo}, got {v!r}")
    if rule.hi is not None and x > rule.hi:
        raise ValueError(f"{what} must be <= {rule.hi}, got {v!r}")
    return x


def _arms(kind: str, arm: Any, arm_names: list[str]) -> tuple[str, ...]:
    if arm is None:
        if len(arm_names) != 1:
            raise ValueError(f"{kind}: say which arm (one of {', '.join(arm_names)}, or '*')")
        return tuple(arm_names)
    if arm == "*":
        return tuple(arm_names)
    items = arm if isinstance(arm, list) else [arm]
    if not items:
        raise ValueError(f"{kind}: arm is an empty list; name one of {', '.join(arm_names)}, or '*'")
    for a in items:
        if not isinstance(a, str) or a not in arm_names:
            raise ValueError(f"{kind}: no arm {a!r}; arms: {', '.join(arm_names)}")
    return tuple(dict.fromkeys(items))  # an arm named twice is faulted once


def _channels(kind: str, family: str, raw: dict) -> tuple[str, ...]:
    if family in ("ctl", "clock"):
        if "channel" in raw:
            raise ValueError(f"{kind} acts on the controller, not on a channel")
        return ()
    v = raw.get("channel")
    items = ["*"] if v is None else v if isinstance(v, list) else [v]
    if not items:
        raise ValueError(f"{kind}: channel is an empty list")
    out: list[str] = []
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


def _direction(kind: str, direction: Any) -> str:
    if direction is None:
        direction = "both"
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")
    return "from_arm" if kind == "phase_offset" else direction  # it delays the arm's outputs only


def _types(types: Any) -> frozenset | None:
    if types is None:
        return None
    items = types if isinstance(types, list) else [types]
    if not all(isinstance(t, (str, int)) and not isinstance(t, bool) for t in items):
        raise ValueError(f"types must be RTDE package letters or primary package types, got {types!r}")
    return frozenset(items)


def _framing(framing: Any) -> str | None:
    if framing is None:
        return None
    if not isinstance(framing, str):
        raise ValueError(f"framing must be a string, got {framing!r}")
    parse_framing(framing)
    return framing


def _seconds(v: Any, what: str) -> float:
    x = _number(v, what)
    if not 0 <= x <= MAX_SECONDS:
        raise ValueError(f"{what} must be between 0 and {MAX_SECONDS:g} s, got {v!r}")
    return x


def _timing(spec: Spec, raw: dict) -> None:
    for key in ("at", "after", "duration"):
        if raw.get(key) is not None:
            setattr(spec, key, _seconds(raw[key], key))
    rep = raw.get("repeat")
    if rep is None:
        return
    if not isinstance(rep, dict) or set(rep) - {"every", "count"} or "every" not in rep:
        raise ValueError(f'repeat is {{"every": seconds, "count": n (optional)}}, got {rep!r}')
    spec.repeat_every = _seconds(rep["every"], "repeat.every")
    if spec.repeat_every <= 0:
        raise ValueError(f"repeat.every must be > 0, got {rep['every']!r}")
    if rep.get("count") is not None:
        c = rep["count"]
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) or c < 1 \
                or c != int(c):
            raise ValueError(f"repeat.count must be a positive integer, got {c!r}")
        spec.repeat_count = int(c)
    if spec.duration is not None and spec.duration >= spec.repeat_every:
        raise ValueError("duration must be shorter than repeat.every")


def _seed(s: Any) -> int | None:
    if s is not None and (isinstance(s, bool) or not isinstance(s, int)):
        raise ValueError(f"seed must be an integer, got {s!r}")
    return s


def catalogue() -> dict[str, Any]:
    """Kinds and their parameters, for ``GET /faults/kinds`` and ``urhil fault kinds``."""
    return {kind: {"family": k.family, "one_shot": k.one_shot,
                   "params": {n: {"default": r.default, "type": r.type, "doc": r.doc,
                                  **({"choices": list(r.choices)} if r.choices else {})}
                              for n, r in k.params.items()}}
            for kind, k in KINDS.items()}


# -- the fault grammar (the module docstring describes it) -----------------------------------------
def grammar() -> str:
    """The grammar's description, for the help of ``urhil fault add`` and the console."""
    doc = __doc__ or ""
    start = doc.find("Fault grammar")
    return doc[start:].strip() if start >= 0 else "see the docstring of urhil.emulator.faults.spec"


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text


def _text(v: Any) -> str:
    """A value as the word that reads back as it (a string that would parse as JSON is quoted)."""
    if isinstance(v, str) and _value(v) is v:
        return v
    return json.dumps(v)


def _split(word: str) -> tuple[list[str], Any]:
    key, eq, value = word.partition("=")
    if not eq:
        raise ValueError(f"{word!r} is not key=value")
    path = key.split(".")
    if not all(path):
        raise ValueError(f"{word!r}: empty field name in {key!r}")
    if len(path) > 1 and path[0] not in OBJECT_KEYS:
        raise ValueError(f"{word!r}: only {' and '.join(OBJECT_KEYS)} have fields of their own")
    return path, _value(value)


def _overlaps(path: list[str], given: dict[tuple[str, ...], str]) -> str | None:
    """The word already given for this field, a field inside it or an object it is inside."""
    p = tuple(path)
    for q, word in given.items():
        if q[:len(p)] == p or p[:len(q)] == q:
            return word
    return None


def _put(spec: dict[str, Any], path: list[str], value: Any, word: str) -> None:
    node = spec
    for i, name in enumerate(path[:-1]):
        child = node.get(name)
        if child is None:
            child = node[name] = {}
        elif not isinstance(child, dict):
            raise ValueError(f"{word!r}: {'.'.join(path[:i + 1])} is not an object")
        node = child
    node[path[-1]] = value


def _check_word_keys(spec: dict[str, Any], words: Iterable[tuple[str, str]]) -> None:
    kind = spec.get("kind")
    if kind is None:
        raise ValueError(f"a fault starts with its kind; one of {', '.join(sorted(KINDS))}")
    _kind(kind, controller=True)
    params = KINDS[kind].params
    for key, word in words:
        if key not in COMMON and key not in params:
            takes = ", ".join(sorted(params)) or "no parameters"
            raise ValueError(f"{word!r}: {kind} has no field {key!r}; it takes {takes}, "
                             f"and {', '.join(sorted(COMMON - {'kind'}))}")


def parse_words(words: Sequence[str], base: dict[str, Any] | None = None) -> dict[str, Any]:
    """The fault spec the words name (the grammar of the module docstring), over ``base``.

    Checks the grammar, the kind and the field names (``ValueError`` naming the word); the values
    are checked by ``parse`` where the fault is added."""
    spec: dict[str, Any] = copy.deepcopy(base) if base is not None else {}
    if not isinstance(spec, dict):
        raise ValueError("a fault spec is a JSON object")
    words = list(words)
    given: dict[tuple[str, ...], str] = {}
    if words and "=" not in words[0]:
        spec["kind"] = words[0]
        given[("kind",)] = words.pop(0)
    for word in words:
        path, value = _split(word)
        if len(path) == 1 and path[0] in LIST_KEYS and (path[0],) in given:
            held = spec[path[0]]
            spec[path[0]] = (held if isinstance(held, list) else [held]) + \
                (value if isinstance(value, list) else [value])
            continue
        earlier = _overlaps(path, given)
        if earlier is not None:
            raise ValueError(f"{word!r}: {'.'.join(path)} is already given by {earlier!r}")
        if len(path) > 1 and not isinstance(spec.get(path[0]), dict):
            spec.pop(path[0], None)  # a word replaces the base's field; a dotted word merges into it
        _put(spec, path, value, word)
        given[tuple(path)] = word
    _check_word_keys(spec, [(p[0], w) for p, w in given.items()])
    return spec


def spec_words(raw: dict[str, Any]) -> list[str]:
    """``raw`` as words of the grammar: ``parse_words(spec_words(raw)) == raw``."""
    kind = raw.get("kind")
    words: list[str] = [kind] if isinstance(kind, str) and kind and "=" not in kind else []
    bare = bool(words)
    for key, value in raw.items():
        if not isinstance(key, str) or not key or "." in key or "=" in key:
            raise ValueError(f"field {key!r} cannot be written as a word")
        if key != "kind" or not bare:
            words += _field_words(key, value)
    return words


def _field_words(key: str, value: Any) -> list[str]:
    if key.split(".")[0] in OBJECT_KEYS and isinstance(value, dict) and value and \
            all(isinstance(k, str) and k and "." not in k and "=" not in k for k in value):
        return [w for k, v in value.items() for w in _field_words(f"{key}.{k}", v)]
    if key in LIST_KEYS and isinstance(value, list) and len(value) > 1 and \
            not any(isinstance(v, (list, dict)) for v in value):
        return [f"{key}={_text(v)}" for v in value]
    return [f"{key}={_text(value)}"]
