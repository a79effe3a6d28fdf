"""The schedule of a fault stepped on given controller times: windows, repeats, conditions."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from urhil.emulator.faults.schedule import NS, TRANSITIONS, S, Schedule, check_condition, evaluate
from urhil.models.ur_enums import RobotMode, SafetyMode

MS = 1_000_000  # ns
CYCLE = 2 * MS  # the times below are cycles of 2 ms


def run(s: Schedule, until_ms: int, condition=lambda t: True) -> list[tuple[int, str]]:
    """Step ``s`` every cycle from 0 to ``until_ms``; the (ms, action) it answered."""
    out = []
    for t in range(0, until_ms * MS + 1, CYCLE):
        act = s.step(t, condition(t))
        if act:
            out.append((t // MS, act))
    return out


def sched(added_ms=0, at=None, after=None, duration=None, every=None, count=None, conditional=False,
          one_shot=False) -> Schedule:
    return Schedule(added_ms * MS, at, after, duration, every, count, conditional, one_shot)


def test_without_timing_a_fault_starts_at_once_and_stays_until_cleared():
    s = sched()
    assert run(s, 100) == [(0, "inject")]
    assert s.state is S.ACTIVE and s.occurrences == 1
    assert s.clear() is True and s.state is S.DONE
    assert s.clear() is False and s.step(200 * MS, True) is None  # done stays done


def test_at_after_and_duration_make_the_window():
    assert run(sched(at=0.010, duration=0.004), 40) == [(10, "inject"), (14, "clear")]
    assert run(sched(added_ms=6, after=0.010, duration=0.004), 40) == [(16, "inject"), (20, "clear")]
    # at in the past: from the moment it was added; at plus after: after counts from at
    assert run(sched(added_ms=8, at=0.002), 20) == [(8, "inject")]
    assert run(sched(at=0.010, after=0.004, duration=0.002), 40) == [(14, "inject"), (16, "clear")]
    s = sched(at=0.010, duration=0.004)
    run(s, 40)
    assert s.state is S.DONE


def test_a_one_shot_fault_is_done_on_the_cycle_after_it_acted():
    s = sched(after=0.004, one_shot=True)
    assert run(s, 20) == [(4, "inject"), (6, "clear")]
    assert s.state is S.DONE and s.occurrences == 1


def test_repeats_start_every_period_and_stop_after_count():
    s = sched(at=0.010, duration=0.004, every=0.020, count=3)
    assert run(s, 120) == [(10, "inject"), (14, "clear"), (30, "inject"), (34, "clear"),
                           (50, "inject"), (54, "clear")]
    assert s.state is S.DONE and s.occurrences == 3
    forever = sched(duration=0.002, every=0.010)
    assert [t for t, a in run(forever, 100) if a == "inject"] == list(range(0, 101, 10))
    assert forever.state is not S.DONE


def test_a_late_start_runs_once_and_keeps_the_grid():
    s = sched(duration=0.001, every=0.010)
    assert s.step(0, True) == "inject" and s.step(MS, True) == "clear"
    assert s.step(95 * MS, True) == "inject"  # nine periods late: one occurrence, not nine
    assert s.step(96 * MS, True) == "clear"
    assert [t for t in range(97, 131) if s.step(t * MS, True) == "inject"] == [100, 110, 120, 130]
    # off-grid cycles: every 5 ms on 2 ms cycles starts at the first cycle at or after 0, 5, 10, 15 ...
    odd = sched(duration=0.001, every=0.005)
    assert [t for t, a in run(odd, 30) if a == "inject"] == [0, 6, 10, 16, 20, 26, 30]


def test_a_condition_fires_when_it_becomes_true_and_rearms_only_after_it_was_false():
    holds = {10, 12, 14, 20, 22, 40}  # ms at which the condition holds
    s = sched(duration=0.001, every=1e-6, conditional=True)
    got = run(s, 50, lambda t: t // MS in holds)
    assert [t for t, a in got if a == "inject"] == [10, 20, 40]  # a rising edge each, not every cycle
    waiting = sched(at=0.030, conditional=True)
    assert run(waiting, 50, lambda t: t // MS in holds) == [(40, "inject")]  # its time, then the condition


def test_clearing_a_waiting_fault_applies_nothing():
    s = sched(at=1.0)
    assert s.step(0, True) is None and s.clear() is False and s.state is S.DONE


def test_the_transition_table_covers_every_move_and_only_those():
    assert set(TRANSITIONS) == {(S.WAITING, "start"), (S.IDLE, "start"), (S.ACTIVE, "end"), (S.ACTIVE, "last"),
                                (S.WAITING, "clear"), (S.IDLE, "clear"), (S.ACTIVE, "clear")}
    assert all(v in (S.ACTIVE, S.IDLE, S.DONE) for v in TRANSITIONS.values())
    assert NS == 10 ** 9


# -- conditions ---------------------------------------------------------------------------------
ARMS = ["left", "right"]


def status(q=(0.0,) * 6, tcp=(0.0,) * 6, speed=(0.0,) * 6, safety="NORMAL", robot="RUNNING"):
    return SimpleNamespace(q_actual=list(q), tcp_pose_actual=list(tcp), tcp_speed_actual=list(speed),
                           safety_mode=SafetyMode[safety], robot_mode=RobotMode[robot])


def test_conditions_evaluate_the_reported_state():
    joint = check_condition({"joint": {"index": 1, "above": -1.2}}, ARMS, "left")
    assert evaluate(joint, status(q=(0, -1.0, 0, 0, 0, 0)), False)
    assert not evaluate(joint, status(q=(0, -1.3, 0, 0, 0, 0)), False)
    tcp = check_condition({"tcp": {"arm": "right", "axis": "z", "below": 0.3}}, ARMS, None)
    assert evaluate(tcp, status(tcp=(0, 0, 0.2, 0, 0, 0)), False)
    assert not evaluate(tcp, status(tcp=(0, 0, 0.3, 0, 0, 0)), False)  # strictly below
    speed = check_condition({"tcp_speed": {"arm": "left", "above": 0.25}}, ARMS, None)
    assert evaluate(speed, status(speed=(0.2, 0.2, 0, 9, 9, 9)), False)  # linear part only: 0.28 m/s
    assert not evaluate(speed, status(speed=(0.1, 0.1, 0.1, 9, 9, 9)), False)
    mode = check_condition({"mode": {"arm": "left", "safety": "protective_stop"}}, ARMS, None)
    assert mode == {"mode": {"arm": "left", "safety": "PROTECTIVE_STOP"}}
    assert evaluate(mode, status(safety="PROTECTIVE_STOP"), False) and not evaluate(mode, status(), False)
    robot = check_condition({"mode": {"arm": "left", "robot": "power_off"}}, ARMS, None)
    assert evaluate(robot, status(robot="POWER_OFF"), False)
    message = check_condition({"message": {"arm": "left", "contains": "pick done"}}, ARMS, None)
    assert evaluate(message, status(), True) and not evaluate(message, status(), False)


def test_conditions_are_normalised():
    assert check_condition({"tcp_speed": {"above": 1}}, ["solo"], None) == {"tcp_speed": {"arm": "solo", "above": 1}}
    assert check_condition({"nth_message": {"arm": "right", "channel": "real-time", "n": 3}}, ARMS, None) == \
        {"nth_message": {"arm": "right", "channel": "realtime", "direction": "from_arm", "n": 3}}


@pytest.mark.parametrize("raw, message", [
    ({"joint": {"arm": "left", "index": 6, "above": 0}}, "when.joint.index must be 0..5"),
    ({"joint": {"arm": "left", "index": 1}}, "when.joint takes exactly one of above / below and index"),
    ({"tcp": {"arm": "left", "axis": "w", "below": 0}}, "when.tcp.axis must be x, y or z, got 'w'"),
    ({"tcp_speed": {"arm": "left", "above": "fast"}}, "when.tcp_speed.above must be a number, got 'fast'"),
    ({"tcp_speed": {"above": 1}}, "when.tcp_speed.arm: say which arm (one of left, right)"),
    ({"mode": {"arm": "left", "safety": "calm"}}, "when.mode.safety: unknown mode 'calm'"),
    ({"nth_message": {"arm": "left", "channel": "rtde", "n": 0}}, "when.nth_message.n must be a positive integer"),
    ({"nth_message": {"arm": "left", "channel": "x", "n": 1}}, "when.nth_message.channel must be a channel name"),
    ({"nth_message": {"arm": "left", "channel": "rtde", "n": 1, "direction": "both"}},
     "when.nth_message.direction must be to_arm or from_arm"),
    ({"rain": {"arm": "left"}}, "unknown condition when.rain; one of joint, tcp"),
    ({"joint": 3}, "when.joint must be an object"),
    ({}, "when is one condition"),
])
def test_a_bad_condition_is_refused_naming_its_field(raw, message):
    with pytest.raises(ValueError) as e:
        check_condition(raw, ARMS, None)
    assert message in str(e.value)
