"""The fault-spec parser and the fault grammar: every valid spec parses and round-trips (through
its dict form and through words), every spec with one broken field gets an error naming it."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.faults import spec as specmod
from urhil.emulator.faults.spec import KINDS, parse, parse_words, spec_words

from tests.faults.specs import ARMS, broken_spec, valid_spec

# No deadline: a loaded host must not turn a slow example into a failure.
PROPERTY = settings(max_examples=300, deadline=None, database=None)


def _same_number(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isclose(a, b, rel_tol=0))


@PROPERTY
@given(valid_spec())
def test_every_valid_spec_parses_as_given(raw):
    spec = parse(raw, ARMS)
    assert spec.kind == raw["kind"] and spec.family == KINDS[raw["kind"]].family
    for name, value in spec.params.items():
        assert _same_number(value, raw.get(name, KINDS[raw["kind"]].params[name].default))
    want_arms = ARMS if raw["arm"] == "*" else [raw["arm"]] if isinstance(raw["arm"], str) else raw["arm"]
    assert list(spec.arms) == list(dict.fromkeys(want_arms))
    if spec.family in ("ctl", "clock"):
        assert spec.channels == ()
    else:
        assert spec.channels and all(c in specmod.CHANNELS or c.startswith("socket:") for c in spec.channels)
    for key in ("at", "after", "duration", "seed", "name"):
        assert getattr(spec, key) == (None if raw.get(key) is None else
                                      str(raw[key]) if key == "name" else raw[key])
    assert spec.repeat_every == (raw["repeat"]["every"] if "repeat" in raw else None)
    assert (spec.when is None) == ("when" not in raw)


@PROPERTY
@given(valid_spec())
def test_every_valid_spec_round_trips_through_its_dict_and_its_words(raw):
    spec = parse(raw, ARMS)
    assert parse(spec.to_dict(), ARMS) == spec
    words = spec_words(raw)
    assert parse_words(words) == raw
    assert parse(parse_words(words), ARMS) == spec
    assert parse(parse_words(spec_words(spec.to_dict())), ARMS) == spec


@PROPERTY
@given(broken_spec())
def test_a_broken_field_gets_an_error_naming_it(case):
    raw, pattern = case
    with pytest.raises(ValueError) as e:
        parse(raw, ARMS)
    assert re.search(pattern, str(e.value)), (str(e.value), pattern)


def test_the_kind_lists_are_views_of_kinds():
    assert specmod.ONE_SHOT == {k for k, v in KINDS.items() if v.one_shot} and "protective_stop" in specmod.ONE_SHOT
    assert specmod.TIMED == {"latency", "slice", "bandwidth", "phase_offset"}
    assert specmod.NETWORK == {k for k, v in KINDS.items() if v.family in ("net", "listen")}
    assert set(specmod.catalogue()) == set(KINDS)
    with pytest.raises(ValueError, match="not available through the proxy"):
        parse({"kind": "protective_stop", "arm": "left"}, ARMS, controller=False)


def test_times_beyond_the_clock_range_are_refused_not_overflowed():
    # 1e308 s was accepted and overflowed to OverflowError in the schedule's nanoseconds
    for key in ("at", "after", "duration"):
        with pytest.raises(ValueError, match=rf"^{key} must be between 0 and 1e\+09 s"):
            parse({"kind": "stall", "arm": "left", key: 1e308}, ARMS)
    with pytest.raises(ValueError, match="repeat.every must be between"):
        parse({"kind": "stall", "arm": "left", "repeat": {"every": 1e308}}, ARMS)
    with pytest.raises(ValueError, match="repeat.count must be a positive integer"):
        parse({"kind": "stall", "arm": "left", "repeat": {"every": 1, "count": float("inf")}}, ARMS)
    with pytest.raises(ValueError, match="latency: delay must be a number"):
        parse({"kind": "latency", "arm": "left", "delay": 10 ** 400}, ARMS)


def test_an_arm_named_twice_is_faulted_once_and_codes_fit_their_int32():
    assert parse({"kind": "clock_offset", "arm": ["left", "left"], "seconds": 1}, ARMS).arms == ("left",)
    with pytest.raises(ValueError, match="protective_stop: code must be <= 2147483647"):
        parse({"kind": "protective_stop", "arm": "left", "code": 2 ** 32 + 153}, ARMS)


# -- the grammar --------------------------------------------------------------------------------
def test_the_docstring_examples_read_as_documented():
    assert parse_words("latency arm=left channel=rtde direction=from_arm delay=0.02 jitter=0.005 "
                       "after=1 duration=2".split()) == {
        "kind": "latency", "arm": "left", "channel": "rtde", "direction": "from_arm", "delay": 0.02,
        "jitter": 0.005, "after": 1, "duration": 2}
    assert parse_words("drop arm=right channel=rtde channel=primary p=0.1 repeat.every=5 "
                       "repeat.count=3".split()) == {
        "kind": "drop", "arm": "right", "channel": ["rtde", "primary"], "p": 0.1,
        "repeat": {"every": 5, "count": 3}}
    assert parse_words(["protective_stop", "arm=left", "when.joint.index=1", "when.joint.above=-1.2"]) == {
        "kind": "protective_stop", "arm": "left", "when": {"joint": {"index": 1, "above": -1.2}}}
    assert parse_words(["popup", "arm=right", "title=check", 'text="true"', "seed=7", "name=ask"]) == {
        "kind": "popup", "arm": "right", "title": "check", "text": "true", "seed": 7, "name": "ask"}
    assert "Fault grammar" in specmod.grammar() and "repeat.every=5" in specmod.grammar()


def test_values_are_json_when_they_parse_and_strings_otherwise():
    got = parse_words(["slice", "arm=*", "channel=socket:grip", "framing=fixed:8", "size=4", "delay=1e-3",
                       "types=[1, 2]", "name=", "seed=-3"])
    assert got == {"kind": "slice", "arm": "*", "channel": "socket:grip", "framing": "fixed:8", "size": 4,
                   "delay": 0.001, "types": [1, 2], "name": "", "seed": -3}
    assert spec_words({"kind": "popup", "text": "5", "title": " 5", "arm": ["left"]}) == \
        ["popup", 'text="5"', 'title=" 5"', 'arm=["left"]']


def test_words_over_a_base_spec_replace_its_fields_and_merge_into_its_objects():
    base = {"kind": "drop", "arm": "left", "channel": ["rtde", "primary"], "p": 0.5,
            "repeat": {"every": 5, "count": 2}}
    assert parse_words(["p=0.1", "channel=dashboard", "repeat.count=3"], base) == {
        "kind": "drop", "arm": "left", "channel": "dashboard", "p": 0.1, "repeat": {"every": 5, "count": 3}}
    assert base["repeat"] == {"every": 5, "count": 2}  # the base is not touched
    assert parse_words(["stall"], base)["kind"] == "stall"


@pytest.mark.parametrize("words, message", [
    (["latency", "left"], "'left' is not key=value"),
    (["latency", "=1"], "'=1': empty field name"),
    (["latency", "when..joint=1"], "'when..joint=1': empty field name"),
    (["latency", "delay.x=1"], "'delay.x=1': only repeat and when have fields"),
    (["latency", "delay=1", "delay=2"], "'delay=2': delay is already given by 'delay=1'"),
    (["latency", "repeat={}", "repeat.every=1"], "'repeat.every=1': repeat.every is already given by 'repeat={}'"),
    (["latency", "when=3", "when.joint.index=1"], "'when.joint.index=1': when.joint.index is already given"),
    (["latency", "repeat.every=1", "repeat.every.x=1"], "'repeat.every.x=1': repeat.every.x is already given"),
    (["latency", "kind=drop"], "'kind=drop': kind is already given by 'latency'"),
    (["latency", "dealy=1"], "'dealy=1': latency has no field 'dealy'; it takes delay, distribution, jitter"),
    (["meteor", "arm=left"], "unknown fault kind 'meteor'; one of"),
    (["arm=left"], "a fault starts with its kind"),
    ([], "a fault starts with its kind"),
])
def test_bad_words_get_an_error_naming_the_word(words, message):
    with pytest.raises(ValueError) as e:
        parse_words(words)
    assert message in str(e.value)


def test_a_dotted_word_into_a_base_value_that_is_no_object_is_refused():
    with pytest.raises(ValueError, match=r"'when.joint.index=1': when.joint is not an object"):
        parse_words(["when.joint.index=1"], {"kind": "stall", "when": {"joint": 3}})


@settings(max_examples=100, deadline=None, database=None)
@given(st.lists(st.text(max_size=8), max_size=6))
def test_any_words_give_a_spec_or_a_value_error(words):
    try:
        got = parse_words(words)
    except ValueError:
        return
    assert isinstance(got, dict) and got["kind"] in KINDS
