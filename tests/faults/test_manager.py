"""The fault manager on a fake host: adding, scheduling and clearing, the log, seeds, pipes,
listeners and clocks, and the /faults routes. Time is the host's cycle counter, stepped here."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from urhil.emulator.faults.manager import FaultManager, derive_seed
from urhil.emulator.faults.pipes import FaultPipe
from urhil.emulator.transport.pipe import CUT_FIN, CUT_RST

BASE_NS = 2_000_000  # one 2 ms cycle
STEP_NS = 2_000_000  # the arms' control period


class FakeHost:
    """What the manager needs of a cell, with the effects recorded instead of applied."""

    controller = True
    aligned_out = True

    def __init__(self, arm_names=("left", "right")) -> None:
        self.arm_names = list(arm_names)
        self.cycle_index = 0
        self.ticks = {a: 0 for a in arm_names}  # arm ticks shifted by clock faults
        self.listening: dict[tuple[str, str], str | None] = {}
        self.restarts: list[tuple[str, float]] = []
        self.released = 0
        self.arms = {a: SimpleNamespace(status=SimpleNamespace(speed_slider=1.0), outbox=[]) for a in arm_names}

    def now_ns(self) -> int:
        return self.cycle_index * BASE_NS

    def cycle(self) -> int:
        return self.cycle_index

    def elapsed(self) -> None:
        return None  # virtual time: between_cycles never waits

    def arm_tick(self, arm: str) -> int:
        return self.cycle_index  # one arm tick per cycle, as the cell counts them

    def arm_time(self, arm: str) -> float:
        return (self.cycle_index + self.ticks[arm]) * STEP_NS / 1e9

    def step_ns(self, arm: str) -> int:
        return STEP_NS

    def arm(self, name: str):
        return self.arms[name]

    def status(self, name: str):
        return SimpleNamespace(q_actual=[0.0, -1.0 if self.cycle_index >= 10 else -1.5, 0, 0, 0, 0])

    def restart_arm(self, name: str, uptime_s: float) -> None:
        self.restarts.append((name, uptime_s))

    def shift_arm_ticks(self, name: str, ticks: int) -> None:
        self.ticks[name] += ticks

    def call(self, fn):
        return fn()

    def release_held(self) -> None:
        self.released += 1

    def listening_channels(self, arm: str) -> list[str]:
        return ["dashboard", "rtde"]

    def set_listening(self, arm: str, channel: str, mode: str | None) -> None:
        self.listening[(arm, channel)] = mode


@pytest.fixture
def m() -> FaultManager:
    return FaultManager(host=FakeHost(), seed=7)


def step(m: FaultManager, cycles: int = 1) -> None:
    for _ in range(cycles):
        m.host.cycle_index += 1
        m.on_cycle()


def events(m: FaultManager) -> list[tuple[str, str, int]]:
    return [(e["id"], e["event"], e["cycle"]) for e in m.log]


def test_add_schedules_and_logs_on_the_cell_clock(m):
    fid = m.add({"kind": "stall", "arm": "left", "channel": "rtde", "after": 0.010, "duration": 0.004})
    assert fid == "f1" and m.list()[0]["state"] == "waiting"
    step(m, 4)
    assert events(m) == [("f1", "add", 0)]
    step(m)  # cycle 5: 10 ms
    assert m.list()[0]["state"] == "active"
    step(m, 2)  # cycle 7: 14 ms
    assert events(m) == [("f1", "add", 0), ("f1", "inject", 5), ("f1", "clear", 7), ("f1", "remove", 7)]
    inject = m.log[1]
    assert inject["time"] == 0.010 and inject["arm_time"] == {"left": 0.010} and inject["channels"] == ["rtde"]
    assert m.list() == [] and m.get_log(since=3)[0]["event"] == "remove"


def test_a_bad_spec_adds_nothing(m):
    with pytest.raises(ValueError, match="latency: jitter must be <= 60"):
        m.add({"kind": "latency", "arm": "left", "jitter": 61})
    assert m.list() == [] and m.log == []
    assert m.add({"kind": "stall", "arm": "left"}) == "f1"  # numbers are not used up by refusals


def test_seeds_derive_from_the_campaign_seed_unless_given(m):
    m.add({"kind": "stall", "arm": "left"})
    m.add({"kind": "stall", "arm": "left", "seed": 42})
    assert [f["seed"] for f in m.list()] == [derive_seed(7, 1), 42]
    m.api("POST", ["faults", "seed"], {"seed": 9}, {})
    m.add({"kind": "stall", "arm": "left"})
    assert m.list()[2]["seed"] == derive_seed(9, 3) != derive_seed(7, 3)
    with pytest.raises(ValueError, match="seed must be an integer, got '9'"):
        m.api("POST", ["faults", "seed"], {"seed": "9"}, {})


def _dropped_pattern(seed: int) -> list[bytes]:
    m = FaultManager(host=FakeHost(), seed=seed)
    p = m.pipe("left", "dashboard")
    m.add({"kind": "drop", "arm": "left", "channel": "dashboard", "direction": "from_arm", "p": 0.5})
    return [p.outbound(b"line %d\n" % i) for i in range(64)]


def test_a_seeded_campaign_replays_exactly():
    a, b, c = _dropped_pattern(1), _dropped_pattern(1), _dropped_pattern(2)
    assert a == b and a != c
    assert 10 < sum(1 for x in a if x) < 54  # p = 0.5: neither all nor none


def test_network_faults_act_on_matching_pipes_old_and_new_and_clear_to_nominal(m):
    left, right = m.pipe("left", "dashboard"), m.pipe("right", "dashboard")
    fid = m.add({"kind": "half_open", "arm": "left", "channel": "dashboard"})
    late = m.pipe("left", "dashboard")
    assert isinstance(late, FaultPipe)
    assert left.outbound(b"a\n") == b"" and late.inbound(b"b\n") == b""  # both directions, new pipes too
    assert right.outbound(b"c\n") == b"c\n"
    assert m.list()[0]["stats"]["dropped"] == 2
    m.clear(fid)
    assert left.outbound(b"d\n") == b"d\n" and left.from_arm.idle and left.to_arm.idle


def test_latency_holds_bytes_until_their_time_and_between_cycles_releases_them(m):
    p = m.pipe("left", "dashboard")
    m.add({"kind": "latency", "arm": "left", "channel": "dashboard", "direction": "from_arm", "delay": 0.003})
    assert p.outbound(b"x\n") == b"" and p.next_due() == 3_000_000
    m.between_cycles()
    assert m.host.released == 0  # the host names cycle 0 (0 ms) as the next: nothing falls before it
    m.host.cycle_index = 2  # between cycles 1 and 2: the next one starts at 4 ms, the bytes are due at 3
    m.between_cycles()
    assert m.clock.now_ns == 3_000_000 and m.host.released == 1 and p.release_outbound() == b"x\n"


def test_disconnect_cuts_matching_connections_once(m):
    a, b = m.pipe("left", "rtde"), m.pipe("left", "dashboard")
    m.add({"kind": "disconnect", "arm": "left", "channel": "rtde", "mode": "rst"})
    assert (a.cut, b.cut) == (CUT_RST, 0)
    assert m.list() == []  # one shot: done as it acted
    assert m.log[1]["detail"] == {"connections": 1}


def test_refuse_closes_listeners_until_cleared_and_blocks_program_sockets(m):
    fid = m.add({"kind": "refuse", "arm": "right", "channel": ["rtde", "socket:grip"]})
    assert m.host.listening[("right", "rtde")] == "refuse"
    assert not m.connect_allowed("right", "socket:grip") and m.connect_allowed("left", "socket:grip")
    m.clear(fid)
    assert m.host.listening[("right", "rtde")] is None and m.connect_allowed("right", "socket:grip")
    m.add({"kind": "refuse", "arm": "left", "channel": "dashboard", "mode": "reset"})
    assert m.pipe("left", "dashboard").cut == CUT_RST  # accepted, then reset


def test_controller_restart_cuts_refuses_restarts_and_gives_the_ports_back(m):
    p = m.pipe("left", "rtde")
    m.add({"kind": "controller_restart", "arm": "left", "delay": 0.010})
    assert p.cut == CUT_FIN and m.host.restarts == [("left", 59.99)]
    assert m.host.listening == {("left", "dashboard"): "refuse", ("left", "rtde"): "refuse"}
    step(m, 5)
    assert m.host.listening == {("left", "dashboard"): None, ("left", "rtde"): None}
    assert m.log[-2]["detail"] == {"by": "schedule", "ports": "back"}


def test_controller_faults_act_on_the_arm_and_clear_undoes_them(m):
    fid = m.add({"kind": "speed_slider", "arm": "right", "fraction": 0.25})
    assert m.host.arms["right"].status.speed_slider == 0.25
    m.clear(fid)
    assert m.host.arms["right"].status.speed_slider == 1.0
    assert m.log[-2]["detail"] == {"by": "user", "right": {"restored": 1.0}}


def test_clock_offset_shifts_ticks_and_clear_shifts_them_back(m):
    m.add({"kind": "clock_offset", "arm": "*", "seconds": 0.5, "duration": 0.010})
    assert m.host.ticks == {"left": 250, "right": 250}
    assert m.log[1]["detail"] == {"ticks": {"left": 250, "right": 250}}
    step(m, 5)
    assert m.host.ticks == {"left": 0, "right": 0}


def test_clock_drift_adds_whole_ticks_at_its_rate_and_clear_undoes_them(m):
    fid = m.add({"kind": "clock_drift", "arm": "left", "ppm": 100_000})  # one tick in ten
    step(m, 25)
    assert m.host.ticks["left"] == 2  # floor(25 ticks * 1e5 ppm)
    m.clear(fid)
    assert m.host.ticks["left"] == 0 and m.log[-2]["detail"]["left"] == {"ticks_undone": 2}


def test_a_clock_fault_after_the_nth_message_fires_and_clears_without_crashing(m):
    # the condition's counter lives in the fault's memo beside the arms' entries
    p = m.pipe("left", "rtde")
    m.add({"kind": "clock_offset", "arm": "left", "seconds": 0.01, "duration": 0.004,
           "when": {"nth_message": {"channel": "rtde", "n": 2}}})
    rtde = b"\x00\x04U\x00"  # one RTDE package of 4 bytes
    p.outbound(rtde)
    step(m)
    assert m.host.ticks["left"] == 0
    p.outbound(rtde)
    step(m)
    assert m.host.ticks["left"] == 5
    step(m, 2)
    assert m.host.ticks["left"] == 0 and [e["event"] for e in m.log][-2:] == ["clear", "remove"]


def test_a_joint_condition_fires_when_the_reported_state_crosses(m):
    m.add({"kind": "speed_slider", "arm": "left", "fraction": 0.5,
           "when": {"joint": {"index": 1, "above": -1.2}}})
    step(m, 9)
    assert m.host.arms["left"].status.speed_slider == 1.0
    step(m)  # the fake arm's shoulder is at -1.0 from cycle 10 on
    assert m.host.arms["left"].status.speed_slider == 0.5 and m.log[-1]["cycle"] == 10


def test_clear_one_all_and_unknown(m):
    a = m.add({"kind": "stall", "arm": "left"})
    b = m.add({"kind": "stall", "arm": "right", "at": 5.0})
    assert m.clear(a) == [a]
    with pytest.raises(LookupError, match=f"no fault 'f9'; faults: {b}"):
        m.clear("f9")
    assert m.clear() == [b] and m.list() == []
    assert [(e["id"], e["event"]) for e in m.log if e["event"] in ("clear", "remove")] == \
        [(a, "clear"), (a, "remove"), (b, "remove")]  # b never acted: nothing to clear


def test_the_faults_routes(m):
    api = m.api
    assert api("POST", ["faults"], {"kind": "stall", "arm": "left"}, {}) == {"id": "f1"}
    assert api("POST", ["faults"], {"faults": [{"kind": "stall", "arm": "right"}]}, {}) == {"ids": ["f2"]}
    with pytest.raises(ValueError, match="no arm 'nobody'"):  # all or nothing
        api("POST", ["faults"], {"faults": [{"kind": "stall", "arm": "left"}, {"kind": "stall", "arm": "nobody"}]},
            {})
    with pytest.raises(ValueError, match="faults must be a list"):
        api("POST", ["faults"], {"faults": {"kind": "stall"}}, {})
    listed = api("GET", ["faults"], {}, {})
    assert [f["id"] for f in listed["faults"]] == ["f1", "f2"] and listed["seed"] == 7
    assert api("GET", ["faults", "f1"], {}, {})["kind"] == "stall"
    assert [e["seq"] for e in api("GET", ["faults", "log"], {}, {"since": "2"})["log"]] == [2, 3]
    assert "latency" in api("GET", ["faults", "kinds"], {}, {})["kinds"]
    p = m.pipe("left", "rtde")
    assert api("GET", ["faults", "connections"], {}, {}) == {"connections": [
        {"arm": "left", "channel": "rtde", "number": 1}]}
    del p  # the manager holds pipes weakly: a closed connection's pipe is gone
    assert api("GET", ["faults", "connections"], {}, {}) == {"connections": []}
    assert api("POST", ["faults", "f1", "clear"], {}, {}) == {"cleared": ["f1"]}
    assert api("DELETE", ["faults", "f2"], {}, {}) == {"cleared": ["f2"]}
    api("POST", ["faults"], {"kind": "stall", "arm": "left"}, {})
    assert api("POST", ["faults", "clear"], {"id": "f3"}, {}) == {"cleared": ["f3"]}
    api("POST", ["faults"], {"kind": "stall", "arm": "left"}, {})
    assert api("DELETE", ["faults"], {}, {}) == {"cleared": ["f4"]}
    with pytest.raises(LookupError, match="no fault 'f99'"):
        api("GET", ["faults", "f99"], {}, {})
    with pytest.raises(LookupError, match="no such endpoint: PUT /faults/log"):
        api("PUT", ["faults", "log"], {}, {})
