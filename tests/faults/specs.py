"""Hypothesis strategies of fault specs: every valid spec, built from ``KINDS`` and the rules of
the spec's fields, and the valid spec with one field broken (with the field's name)."""

from __future__ import annotations

import math
from typing import Any

from hypothesis import strategies as st
from urhil.emulator.faults.spec import DIRECTIONS, KINDS, MAX_SECONDS, Kind, Param
from urhil.models.ports import ALIASES, CHANNELS
from urhil.models.ur_enums import RobotMode, SafetyMode

ARMS = ["left", "right"]
NUMBER = st.floats(allow_nan=False, allow_infinity=False)
# Texts, and texts that read as JSON or look like words (the grammar must quote or keep them).
TEXT = st.text(max_size=12) | st.sampled_from(["5", " 5", "-1e3", "true", "null", "NaN", "[1]", '"q"', "{}",
                                               "", " ", "a=b", "x.y", "'", "\\"])
SECONDS = st.floats(min_value=0, max_value=MAX_SECONDS, allow_nan=False)


def param_value(p: Param) -> st.SearchStrategy:
    """A value of ``p`` in its legal range."""
    if p.type == "bool":
        return st.booleans()
    if p.type == "str":
        return st.sampled_from(p.choices) if p.choices else TEXT
    ints = st.integers(min_value=None if p.lo is None else math.ceil(p.lo),
                       max_value=None if p.hi is None else math.floor(p.hi))
    if p.type == "int":
        return ints | ints.filter(lambda i: abs(i) < 2 ** 53).map(float)  # 3.0 is an integer too
    return ints | st.floats(min_value=p.lo, max_value=p.hi, allow_nan=False, allow_infinity=False)


@st.composite
def params(draw, k: Kind) -> dict[str, Any]:
    """Required parameters always, the others sometimes."""
    return {n: draw(param_value(p)) for n, p in k.params.items()
            if p.default is None or draw(st.booleans())}


socket_channel = TEXT.filter(bool).map(lambda s: "socket:" + s)
one_channel = st.sampled_from([*CHANNELS, *ALIASES, "*", "socket:*"]) | socket_channel
arm = st.sampled_from([*ARMS, "*"]) | st.lists(st.sampled_from(ARMS), min_size=1, max_size=3)
channel = one_channel | st.lists(one_channel, min_size=1, max_size=3)
types = st.lists(st.sampled_from("UVOIN") | st.integers(0, 255), max_size=3) | st.sampled_from("UV")
framing = st.sampled_from(["raw", "line"]) | st.integers(1, 4096).map(lambda n: f"fixed:{n}")

bound = st.sampled_from(["above", "below"]).flatmap(lambda b: st.fixed_dictionaries({b: NUMBER}))


def _cond(name: str, fields: st.SearchStrategy) -> st.SearchStrategy:
    return st.tuples(st.sampled_from(ARMS), fields).map(lambda t: {name: {"arm": t[0], **t[1]}})


def _merged(*parts: st.SearchStrategy) -> st.SearchStrategy:
    return st.tuples(*parts).map(lambda ds: {k: v for d in ds for k, v in d.items()})


mode = (st.fixed_dictionaries({"safety": st.sampled_from(list(SafetyMode.__members__))})
        | st.fixed_dictionaries({"robot": st.sampled_from(list(RobotMode.__members__))
                                 | st.sampled_from(["running", "Power_Off"])}))
condition = st.one_of(
    _cond("joint", _merged(st.fixed_dictionaries({"index": st.integers(0, 5)}), bound)),
    _cond("tcp", _merged(st.fixed_dictionaries({"axis": st.sampled_from("xyz")}), bound)),
    _cond("tcp_speed", bound),
    _cond("message", st.fixed_dictionaries({"contains": TEXT})),
    _cond("mode", mode),
    _cond("nth_message", st.fixed_dictionaries(
        {"channel": st.sampled_from([*CHANNELS, *ALIASES]) | socket_channel, "n": st.integers(1, 10 ** 6)},
        optional={"direction": st.sampled_from(["to_arm", "from_arm"])})),
)


@st.composite
def timing(draw) -> dict[str, Any]:
    out = draw(st.fixed_dictionaries({}, optional={"at": SECONDS, "after": SECONDS, "duration": SECONDS}))
    if draw(st.booleans()):
        every = draw(st.floats(min_value=1e-6, max_value=MAX_SECONDS))
        out["repeat"] = {"every": every, **draw(st.fixed_dictionaries({}, optional={
            "count": st.integers(1, 10 ** 6)}))}
        if "duration" in out:
            out["duration"] = draw(st.floats(min_value=0, max_value=every, exclude_max=True))
    return out


@st.composite
def valid_spec(draw, kinds: list[str] | None = None) -> dict[str, Any]:
    """Any valid spec of a two-arm cell (``kinds``: of these kinds only)."""
    kind = draw(st.sampled_from(kinds or sorted(KINDS)))
    k = KINDS[kind]
    raw: dict[str, Any] = {"kind": kind, "arm": draw(arm), **draw(params(k)), **draw(timing())}
    where = {"direction": st.sampled_from(DIRECTIONS), "types": types, "framing": framing}
    if k.family in ("net", "listen"):
        where["channel"] = channel
    raw.update(draw(st.fixed_dictionaries({}, optional=where)))
    raw.update(draw(st.fixed_dictionaries({}, optional={"when": condition, "seed": st.integers(),
                                                        "name": TEXT})))
    return raw


# -- one field broken: (spec, a pattern the error message must match) --------------------------
def _not(*values: Any) -> Any:
    return lambda v: v not in values


BAD_VALUE = st.one_of(TEXT, st.booleans(), st.lists(st.integers(), max_size=2), st.none())


def _bad_kind(draw, raw):
    raw["kind"] = draw(TEXT.filter(_not(*KINDS)) | st.integers() | st.none() | st.lists(TEXT, max_size=2))
    return raw, r"^unknown fault kind"


def _bad_arm(draw, raw):
    bad_name = TEXT.filter(_not(*ARMS, "*"))
    raw["arm"] = draw(bad_name | st.integers() | st.none() | st.just([])
                      | st.tuples(st.sampled_from(ARMS), bad_name).map(list))
    return raw, r"\barm\b"


def _bad_channel(draw, raw):
    if KINDS[raw["kind"]].family in ("ctl", "clock"):
        raw["channel"] = draw(one_channel)  # controller kinds take no channel at all
    else:
        bad = TEXT.filter(lambda s: s not in (*CHANNELS, *ALIASES, "*") and not s.startswith("socket:"))
        raw["channel"] = draw(bad | st.just("socket:") | st.integers() | st.just([])
                              | st.tuples(st.sampled_from(CHANNELS), bad).map(list))
    return raw, r"\bchannel\b"


def _bad_direction(draw, raw):
    raw["direction"] = draw(TEXT.filter(_not(*DIRECTIONS)) | st.integers() | st.booleans())
    return raw, r"^direction must be"


BOUNDED = [(k, n) for k, v in KINDS.items() for n, p in v.params.items()
           if p.type in ("number", "int") and (p.lo is not None or p.hi is not None)]
TYPED = [(k, n) for k, v in KINDS.items() for n in v.params]


def _out_of_range(draw, raw):
    kind, name = draw(st.sampled_from(BOUNDED))
    raw = draw(valid_spec([kind]))
    p = KINDS[kind].params[name]
    below = p.hi is None or (p.lo is not None and draw(st.booleans()))
    if p.type == "int":
        value = draw(st.integers(max_value=math.ceil(p.lo) - 1) if below
                     else st.integers(min_value=math.floor(p.hi) + 1))
    else:
        value = draw(st.floats(max_value=p.lo, exclude_max=True, allow_infinity=False) if below
                     else st.floats(min_value=p.hi, exclude_min=True, allow_infinity=False))
    raw[name] = value
    return raw, rf"^{kind}: {name} must be"


def _wrong_type(draw, raw):
    kind, name = draw(st.sampled_from(TYPED))
    raw = draw(valid_spec([kind]))
    t = KINDS[kind].params[name].type
    if t == "bool":
        wrong = st.integers() | TEXT | st.none()
    elif t == "str":
        wrong = NUMBER | st.booleans() | st.none()
    elif t == "int":
        wrong = TEXT | st.booleans() | st.none() | st.floats(-1e9, 1e9).filter(lambda x: x != int(x))
    else:
        wrong = TEXT | st.booleans() | st.none() | st.sampled_from([float("nan"), float("inf")])
    raw[name] = draw(wrong)
    return raw, rf"^{kind}: {name} must be"


def _bad_time(draw, raw):
    key = draw(st.sampled_from(["at", "after", "duration"]))
    raw[key] = draw(st.floats(max_value=0, exclude_max=True) | st.floats(min_value=MAX_SECONDS, exclude_min=True)
                    | TEXT | st.booleans() | st.lists(st.integers(), max_size=2))
    return raw, rf"^{key} must be"


def _bad_repeat(draw, raw):
    bad_every = st.floats(max_value=0) | st.floats(min_value=MAX_SECONDS, exclude_min=True) | TEXT \
        | st.booleans() | st.none()
    bad_count = st.integers(max_value=0) | st.floats(-1e9, 1e9).filter(lambda x: x < 1 or x != int(x)) \
        | st.booleans() | TEXT
    raw["repeat"] = draw(st.one_of(
        NUMBER, TEXT, st.lists(st.integers(), max_size=2), st.just({}), st.just({"count": 2}),
        bad_every.map(lambda e: {"every": e}),
        bad_count.map(lambda c: {"every": 1.0, "count": c}),
        st.just({"every": 1.0, "times": 2})))
    raw.pop("duration", None)
    return raw, r"^repeat"


def _bad_condition(draw, raw):
    raw["arm"] = "*"  # with one arm, a condition without one would be that arm's
    raw["when"] = draw(st.one_of(
        NUMBER, TEXT, st.just({}), st.just({"joint": {"arm": "left", "index": 1, "above": 0},
                                            "tcp_speed": {"arm": "left", "above": 1}}),
        TEXT.filter(_not("joint", "tcp", "tcp_speed", "message", "mode", "nth_message"))
            .map(lambda c: {c: {"arm": "left"}}),
        st.sampled_from(ARMS).map(lambda a: {"joint": a}),
        st.integers().filter(lambda i: not 0 <= i <= 5).map(lambda i: {"joint": {"arm": "left", "index": i,
                                                                                 "above": 0}}),
        st.just({"joint": {"arm": "left", "index": 1}}),
        st.just({"joint": {"arm": "left", "index": 1, "above": 0, "below": 1}}),
        BAD_VALUE.map(lambda v: {"tcp_speed": {"arm": "left", "above": v}}),
        TEXT.filter(_not(*"xyz")).map(lambda a: {"tcp": {"arm": "left", "axis": a, "below": 0.3}}),
        BAD_VALUE.filter(lambda v: not isinstance(v, str)).map(lambda v: {"message": {"arm": "left",
                                                                                      "contains": v}}),
        TEXT.filter(lambda m: m.upper() not in SafetyMode.__members__)
            .map(lambda m: {"mode": {"arm": "left", "safety": m}}),
        st.integers(max_value=0).map(lambda n: {"nth_message": {"arm": "left", "channel": "rtde", "n": n}}),
        st.just({"nth_message": {"arm": "left", "channel": "bogus", "n": 1}}),
        st.just({"nth_message": {"arm": "left", "channel": "rtde", "n": 1, "direction": "both"}}),
        TEXT.filter(_not(*ARMS)).map(lambda a: {"tcp_speed": {"arm": a, "above": 1}}),
        st.just({"tcp_speed": {"above": 1}}),  # which arm, of two
    ))
    return raw, r"^(unknown condition )?when\b"


def _bad_seed(draw, raw):
    raw["seed"] = draw(TEXT | st.booleans() | st.floats(allow_nan=False) | st.lists(st.integers(), max_size=2))
    return raw, r"^seed must be an integer"


def _unknown_field(draw, raw):
    known = set(KINDS[raw["kind"]].params) | {"kind", "arm", "channel", "direction", "types", "framing",
                                              "at", "after", "duration", "repeat", "when", "seed", "name"}
    key = draw(st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=10).filter(_not(*known)))
    raw[key] = draw(NUMBER)
    return raw, rf"^{raw['kind']}: unknown parameter\(s\) (.*, )?{key}\b"


def _bad_framing(draw, raw):
    raw["framing"] = draw(TEXT.filter(lambda s: s not in ("raw", "line") and not s.startswith("fixed:"))
                          | st.sampled_from(["fixed:0", "fixed:-3", "fixed:", "fixed:x"]) | NUMBER)
    return raw, r"^framing must be"


def _bad_types(draw, raw):
    raw["types"] = draw(st.sampled_from([[True], [1.5], [None], [["U"]], {"U": 1}, 1.5, False]))
    return raw, r"^types must be"


BREAKERS = [_bad_kind, _bad_arm, _bad_channel, _bad_direction, _out_of_range, _wrong_type, _bad_time,
            _bad_repeat, _bad_condition, _bad_seed, _unknown_field, _bad_framing, _bad_types]


@st.composite
def broken_spec(draw) -> tuple[dict[str, Any], str]:
    """A valid spec with one field broken, and a pattern of the error that names that field."""
    breaker = draw(st.sampled_from(BREAKERS))
    return breaker(draw, draw(valid_spec()))
