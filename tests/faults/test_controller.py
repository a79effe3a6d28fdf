"""Controller and safety faults, in process on the virtual clock: every channel agrees."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from urhil.emulator.arm.enums import RuntimeState, SafetyMode
from urhil.scenarios.tasks import paired_trace

from tests.faults.wire import RTDE, Lines, Primary, make_cell

CYCLES_PER_S = 500  # ur10e


class Forever:
    """A program engine that runs until stopped (the interpreter's stand-in)."""

    def start(self, program):
        return []

    def step(self):
        return False

    def stop(self):
        pass


def clients(c, arm: str = "left"):
    return RTDE(c, arm), Primary(c, arm), Lines(c, arm)


def pump(c, cs, cycles: int) -> None:
    r, p, d = cs
    for _ in range(cycles):
        c.cycle()
        for x in (r, p, d):
            x.read()
        r._split()
    p.parse()


def test_protective_stop_is_consistent_on_every_channel_and_unlocks_only_after_5_s():
    c = make_cell()
    r, p, d = cs = clients(c)
    pump(c, cs, 60)  # one primary state package at least
    assert p.robot_modes[-1]["protective"] is False
    c.faults.add({"kind": "protective_stop", "arm": "left", "code": 157, "argument": 2,
                  "text": "Joint 2 position limit exceeded"})
    pump(c, cs, 60)
    last = r.packages[-1]
    assert last[1] == 3  # RTDE safety_mode PROTECTIVE_STOP
    assert last[2] & (1 << 2) and last[2] & (1 << 10) and not last[2] & 1  # bits: stopped, not normal
    assert p.safety_messages[-1] == 3 and (157, 2) in p.error_codes
    assert p.robot_modes[-1]["protective"] is True and p.robot_modes[-1]["robot_mode"] == 7
    assert d.ask("safetymode") == "Safetymode: PROTECTIVE_STOP"
    assert d.ask("safetystatus") == "Safetystatus: PROTECTIVE_STOP"
    assert "5" in d.ask("unlock protective stop")  # refused within 5 s
    assert d.ask("safetymode") == "Safetymode: PROTECTIVE_STOP"
    pump(c, cs, 5 * CYCLES_PER_S)
    assert d.ask("unlock protective stop") == "Protective stop releasing"
    pump(c, cs, 60)
    assert r.packages[-1][1] == 1 and r.packages[-1][2] & 1
    assert p.safety_messages[-1] == 1 and p.robot_modes[-1]["protective"] is False
    assert d.ask("safetystatus") == "Safetystatus: NORMAL"
    # The other arm saw nothing.
    assert c.arms["right"].status.safety_mode == SafetyMode.NORMAL


def test_estop_needs_release_before_power_on():
    c = make_cell(boot="power_off")
    d = Lines(c, "left")
    fid = c.faults.add({"kind": "robot_estop", "arm": "left"})
    d.step(2)
    assert d.ask("safetystatus") == "Safetystatus: ROBOT_EMERGENCY_STOP"
    d.ask("power on")
    d.step(CYCLES_PER_S)
    assert d.ask("robotmode") == "Robotmode: POWER_OFF"  # refused while pressed
    c.faults.clear(fid)  # the button is released
    d.step(2)
    assert d.ask("safetymode") == "Safetymode: NORMAL"
    assert d.ask("robotmode") == "Robotmode: POWER_OFF"  # released is not powered
    d.ask("power on")
    d.step(CYCLES_PER_S)
    assert d.ask("robotmode") == "Robotmode: IDLE"


def test_system_estop_with_a_duration_releases_itself():
    c = make_cell()
    d = Lines(c, "left")
    c.faults.add({"kind": "system_estop", "arm": "left", "duration": 0.1})
    d.step(5)
    assert d.ask("safetystatus") == "Safetystatus: SYSTEM_EMERGENCY_STOP"
    assert d.ask("robotmode") == "Robotmode: POWER_OFF"
    d.step(60)
    assert d.ask("safetystatus") == "Safetystatus: NORMAL"


def test_safeguard_stop_resets_when_cleared_and_violation_latches():
    c = make_cell()
    d = Lines(c, "left")
    fid = c.faults.add({"kind": "safeguard_stop", "arm": "left"})
    d.step(2)
    assert d.ask("safetymode") == "Safetymode: SAFEGUARD_STOP"
    c.faults.clear(fid)
    d.step(2)
    assert d.ask("safetymode") == "Safetymode: NORMAL"
    c.faults.add({"kind": "violation", "arm": "left"})
    d.step(2)
    assert d.ask("safetymode") == "Safetymode: VIOLATION"
    c.faults.clear()
    d.step(2)
    assert d.ask("safetymode") == "Safetymode: VIOLATION"  # only restart safety clears it
    d.ask("restart safety")
    d.step(2)
    assert d.ask("safetymode") == "Safetymode: NORMAL"


def test_fault_and_power_loss_cut_power():
    c = make_cell()
    p = Primary(c, "left")
    c.faults.add({"kind": "power_loss", "arm": "left", "code": 204})
    p.step(60)
    assert p.robot_modes[-1]["robot_mode"] == 3 and not p.robot_modes[-1]["power_on"]  # POWER_OFF
    assert (204, 0) in p.error_codes
    c.faults.add({"kind": "fault", "arm": "right"})
    c.run_cycles(2)
    assert c.arms["right"].status.safety_mode == SafetyMode.FAULT


@pytest.mark.parametrize("kind", ["runtime_exception", "program_halt"])
def test_a_running_program_is_stopped(kind):
    c = make_cell()
    arm = c.arms["left"]
    arm.slot.engine = Forever()
    p = Primary(c, "left")
    arm.run_program("pick", "def pick():\n  sleep(100)\nend\n")
    p.step(5)
    assert arm.slot.state == RuntimeState.PLAYING
    c.faults.add({"kind": kind, "arm": "left", "text": "index out of bounds"} if kind == "runtime_exception"
                 else {"kind": kind, "arm": "left"})
    p.step(60)
    assert arm.slot.state == RuntimeState.STOPPED
    assert ("PROGRAM_XXX_STOPPED", "pick") in p.keys
    if kind == "runtime_exception":
        assert any("index out of bounds" in t for t in p.runtime_exceptions)
    assert p.robot_modes[-1]["running"] is False


def test_blocking_popup_pauses_and_clearing_resumes():
    c = make_cell()
    arm = c.arms["left"]
    arm.slot.engine = Forever()
    p = Primary(c, "left")
    arm.run_program("pick", "def pick():\n  sleep(100)\nend\n")
    p.step(2)
    fid = c.faults.add({"kind": "popup", "arm": "left", "text": "Check the gripper"})
    p.step(10)
    assert arm.slot.state == RuntimeState.PAUSED and any("Check the gripper" in x for x in p.popups)
    c.faults.clear(fid)
    p.step(3)
    assert arm.slot.state == RuntimeState.PLAYING


def test_speed_slider_and_reduced_mode_come_back_when_cleared():
    c = make_cell()
    p, d = Primary(c, "left"), Lines(c, "left")
    a = c.faults.add({"kind": "speed_slider", "arm": "left", "fraction": 0.3})
    b = c.faults.add({"kind": "reduced_mode", "arm": "left"})
    p.step(60)
    assert p.robot_modes[-1]["slider"] == 0.3
    assert d.ask("safetymode") == "Safetymode: REDUCED"
    c.faults.clear(a)
    c.faults.clear(b)
    p.step(60)
    assert p.robot_modes[-1]["slider"] == 1.0
    assert d.ask("safetymode") == "Safetymode: NORMAL"


def test_controller_restart_drops_every_port_and_comes_back_fresh():
    c = make_cell(boot="power_off")
    d, r = Lines(c, "left"), RTDE(c, "left")
    d.ask("power on")
    d.step(CYCLES_PER_S)
    assert d.ask("robotmode") == "Robotmode: IDLE"
    c.arms["left"].status.registers.input_int[3] = 7
    right_before = c.arms["right"].status.time
    c.faults.add({"kind": "controller_restart", "arm": "left", "delay": 0.5})
    d.step(3)
    r.read()
    assert d.closed == "fin" and r.closed == "fin"
    import socket

    from tests.faults.wire import endpoint

    with pytest.raises(ConnectionRefusedError):
        socket.create_connection(endpoint(c, "left", "dashboard"), timeout=1)
    c.run_cycles(CYCLES_PER_S // 2)
    d2 = Lines(c, "left")
    assert d2.ask("robotmode") == "Robotmode: POWER_OFF"  # a fresh boot
    r2 = RTDE(c, "left")
    r2.step(3)
    assert 59.9 < r2.packages[-1][0] < 60.1  # controller uptime restarted
    assert c.arms["left"].status.registers.input_int[3] == 0
    assert c.arms["right"].status.time > right_before + 0.5  # the other arm ran on
    events = [(e["event"], e["kind"]) for e in c.faults.log]
    assert ("inject", "controller_restart") in events and ("clear", "controller_restart") in events


def test_physics_traces_pair_by_cell_cycle_across_a_controller_restart():
    """The left arm's time goes back with its boot, the cell's cycles do not: the traces pair by
    cycle, in the newest boot that reaches the window (scenarios.tasks.paired_trace)."""
    c = make_cell()
    c.arms["right"].move_joints([-0.5, -1.2, 1.2, -1.6, -1.5, 0.0], v=0.5, a=1.0)  # right moves throughout
    c.run_cycles(250)
    c.faults.add({"kind": "controller_restart", "arm": "left", "delay": 0.2})
    c.run_cycles(500)
    left = c.trace("left", cycles=True)
    back = [i for i in range(1, len(left)) if left[i][0] < left[i - 1][0]]
    assert len(back) == 1 and all(b[2] - a[2] == 1 for a, b in zip(left, left[1:], strict=False))
    booted = {round(t, 6): k for t, _, k in left[back[0]:]}
    t_from = left[back[0]][0] + 0.2  # a window both boots reach (before: 60 s .. 60.5 s)
    assert any(t >= t_from for t, _, _ in left[:back[0]])
    right = {k: q for _, q, k in c.trace("right", cycles=True)}
    pairs = paired_trace(SimpleNamespace(control=c), t_from)
    assert len(pairs) > 100
    assert all(round(t, 6) in booted and qr == right[booted[round(t, 6)]] for t, _, qr in pairs)
    by_time = {round(t, 6): q for t, q in c.trace("right")}  # the old pairing: another instant
    assert any(by_time.get(round(t, 6)) not in (None, qr) for t, _, qr in pairs)


def test_clock_offset_and_drift_are_exact():
    c = make_cell()
    r = RTDE(c, "left")
    r.step(2)
    t0 = r.packages[-1][0]
    fid = c.faults.add({"kind": "clock_offset", "arm": "left", "seconds": 12.5})
    r.step(1)
    assert round((r.packages[-1][0] - t0) / 0.002) == 1 + 6250
    c.faults.clear(fid)
    r.step(1)
    assert round((r.packages[-1][0] - t0) / 0.002) == 2
    n = len(r.packages)
    c.faults.add({"kind": "clock_drift", "arm": "left", "ppm": 1000.0})  # one tick skipped per 1000
    r.step(3100)
    d = [round((b[0] - a[0]) / 0.002) for a, b in zip(r.packages[n - 1:], r.packages[n:], strict=False)]
    assert d.count(2) == 3 and d.count(1) == len(d) - 3
    n = len(r.packages)
    c.faults.clear()
    c.faults.add({"kind": "clock_drift", "arm": "right", "ppm": -2000.0})  # ticks repeated
    rr = RTDE(c, "right")
    rr.step(1500)
    d = [round((b[0] - a[0]) / 0.002) for a, b in zip(rr.packages, rr.packages[1:], strict=False)]
    assert d.count(0) == 3 or d.count(0) == 2


def run_conditional() -> tuple[int, list]:
    c = make_cell(servers=False)
    c.faults.add({"kind": "protective_stop", "arm": "left",
                  "when": {"joint": {"arm": "left", "index": 1, "above": -1.3}}})
    c.arms["left"].move_joints([0.2, -1.0, 1.2, -1.6, -1.5, 0.0], v=1.0, a=2.0)
    for _ in range(1500):
        c.cycle()
        if c.arms["left"].status.safety_mode == SafetyMode.PROTECTIVE_STOP:
            break
    inject = [e for e in c.faults.log if e["event"] == "inject"]
    return c.cycle_index, inject


def test_a_conditional_fault_fires_on_the_same_cycle_in_two_runs():
    a, b = run_conditional(), run_conditional()
    assert a == b
    cycle, inject = a
    assert len(inject) == 1 and inject[0]["cycle"] == cycle - 1
    assert 10 < cycle < 1500


def test_message_condition_and_schedules():
    c = make_cell(servers=False)
    c.faults.add({"kind": "reduced_mode", "arm": "left", "duration": 0.01,
                  "when": {"message": {"arm": "left", "contains": "pick done"}}})
    c.faults.add({"kind": "speed_slider", "arm": "right", "fraction": 0.5, "at": 0.1, "duration": 0.02,
                  "repeat": {"every": 0.05, "count": 3}})
    c.run_cycles(10)
    c.arms["left"].text("pick done")
    c.run_cycles(200)
    log = [(e["id"], e["event"], e["cycle"]) for e in c.faults.log if e["event"] in ("inject", "clear")]
    assert ("f1", "inject", 10) in log and ("f1", "clear", 15) in log  # the cycle after the message
    assert [x[2] for x in log if x[0] == "f2"] == [50, 60, 75, 85, 100, 110]
    assert c.arms["right"].status.speed_slider == 1.0
    assert c.faults.list() == [f for f in c.faults.list() if f["id"] == "f1"]


@pytest.mark.parametrize("spec,message", [
    ({"kind": "nope"}, "unknown fault kind"),
    ({"kind": "latency", "arm": "left", "delay": "x"}, "delay must be a number"),
    ({"kind": "latency", "arm": "left", "dleay": 1}, "unknown parameter(s) dleay"),
    ({"kind": "latency", "delay": 1}, "say which arm"),
    ({"kind": "latency", "arm": "middle"}, "no arm 'middle'"),
    ({"kind": "drop", "arm": "left", "p": 2}, "p must be <= 1"),
    ({"kind": "latency", "arm": "left", "channel": "rtdee"}, "unknown channel"),
    ({"kind": "protective_stop", "arm": "left", "channel": "rtde"}, "acts on the controller"),
    ({"kind": "speed_slider", "arm": "left"}, "'fraction' is required"),
    ({"kind": "stall", "arm": "left", "when": {"joint": {"index": 9, "above": 1}}}, "index must be 0..5"),
    ({"kind": "stall", "arm": "left", "repeat": {"every": 1}, "duration": 2}, "shorter than repeat"),
])
def test_bad_specs_are_clear_errors(spec, message):
    c = make_cell(servers=False)
    with pytest.raises(ValueError) as e:
        c.faults.add(spec)
    assert message in str(e.value)
    assert c.faults.list() == []


@pytest.mark.parametrize("fraction", [1.0, 0.5, 0.25])
def test_speed_slider_slows_a_move_in_time_and_its_velocity_reference_with_it(fraction):
    """The slider stretches a movej in time; the servo reference's velocity is per second of the
    cell (the position's own rate), not per second of the stretched motion."""
    c = make_cell(arms=1, servers=False)
    arm = c.arms["arm0"]
    arm.status.speed_slider = fraction
    arm.move_joints([0.3, -1.4, 1.4, -1.6, -1.5, 0.2], v=0.5, a=1.0)
    step = arm.step_time
    qs, qds = [], []
    for _ in range(int(3.0 / fraction / step)):  # to cruise at the slider's pace
        c.cycle()
        qs.append(arm.ref.q.copy())
        qds.append(arm.ref.qd.copy())
    fd = [(b - a) / step for a, b in zip(qs, qs[1:], strict=False)]
    err = max(float(abs(f - qd).max()) for f, qd in zip(fd, qds[1:], strict=True))
    assert err < 1.0 * step * 1.01, err  # within one cycle's acceleration (a = 1 rad/s^2)
    peak = max(float(abs(qd).max()) for qd in qds)
    assert peak == pytest.approx(0.5 * fraction, rel=0.02)  # the leading joint cruises at v x slider
