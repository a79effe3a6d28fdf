"""Faults on one arm of a UR10e cell (a protective stop on a UR10 cell too) mid-carry with the ur_rtde backend (controller/hal/urrtde.py,
SDU's ur_rtde unmodified; the emulator in its own process, as ur_rtde holds the GIL while it
blocks): a dropped RTDE link, 50 ms of added RTDE latency, a protective stop on either arm. Each
time the other arm's hold is commanded promptly, both arms come to rest (physics trace) and the
recovery completes the carry.

After a protective stop's recovery further faults may follow (stale: ur_rtde's state getters and
its script re-upload hold the GIL and stall both poll threads, 100-300 ms on a loaded host; the
recovery then runs again without a lockout): the run that resumed is the first after the fault's
run that got a state, not simply the next one (one aborted before its first cycle has no start).
Across a dropped link the servo targets never hang and the backend replaces ur_rtde's control
interface (which then reconnects forever); a crash of its process is a failed call."""

from __future__ import annotations

import time

import numpy as np
import pytest
from urhil.controller.hal import HalError
from urhil.scenarios.tasks import carry_errors

from tests.integration.controller_cell import UR_RTDE_P95, carry_with_fault, controller_for, standard_carry
from tests.integration.test_controller_faults import rest_time

pytest.importorskip("rtde_control")

# name -> (fault spec or None for a protective stop, fault kinds the supervisor may report, stale_after)
FAULTS = {
    "rtde_disconnect": ({"kind": "disconnect", "channel": "rtde", "mode": "fin"}, {"rtde_link", "stale", "control_link"},
                        0.25),
    # stale_after 46 ms: under the 50 ms latency, above most of a loaded host's delays
    "latency_50ms": ({"kind": "latency", "channel": "rtde", "delay": 0.05, "duration": 1.5}, {"stale"}, 0.046),
    # ur_rtde may see its script stop (control_link, program) before the state shows the stop
    "protective_stop": (None, {"protective_stop", "control_link", "program", "command"}, 0.25),
}
CASES = [("rtde_disconnect", "left", "ur10e"), ("latency_50ms", "right", "ur10e"), ("protective_stop", "left", "ur10e"),
         ("protective_stop", "right", "ur10e"), ("protective_stop", "left", "ur10"), ("protective_stop", "right", "ur10")]


@pytest.mark.parametrize(("fault", "arm", "model"), CASES)
def test_fault_mid_carry_on_ur_rtde(start_emulator, fault: str, arm: str, model: str) -> None:
    spec, kinds, stale_after = FAULTS[fault]
    emu = start_emulator("--model", model, "--boot", "running")
    c = controller_for(emu, model, backend="ur_rtde", stale_after=stale_after)
    c.connect()
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start, max_recoveries=10)
        def inject() -> None:
            if spec is None:
                emu.control.safety(arm, "protective_stop")
            else:
                emu.control.add_fault({**spec, "arm": arm})

        t0 = time.perf_counter()
        res, t_inj, f = carry_with_fault(c, task, arm, inject, f"ur_rtde {fault}/{arm}", tcp_speed=0.25,
                                         max_recoveries=10)
        wall = time.perf_counter() - t0
        other = "right" if arm == "left" else "left"
        k_other = c.names.index(other)
        print(f"ur_rtde {fault}/{arm}: fault {f.kind} ({f.detail}) {(f.news_at - t_inj) * 1e3:.1f} ms after "
              f"injection; {other} hold commanded {(f.stopped_at - f.news_at) * 1e3:.2f} ms after the news, "
              f"{f.other_states_between} of its states between; carry with recovery {wall:.1f} s")
        assert f.kind in kinds
        assert f.stopped_at >= f.news_at and f.stopped_at - f.news_at < 0.05
        if f.news_seq:  # news in a state (a control-link loss has no controller instant to count from)
            assert f.other_states_between <= 2
        k_run = next(k for k, r in enumerate(res.runs) if r.fault is f)
        resumed = [r for r in res.runs[k_run + 1:] if r.cycles > 0]
        assert resumed, "no run after the fault got a state"
        t_stop = c.sync.clocks[k_other].to_ctrl(f.stopped_at)
        t_resume = resumed[0].t_ctrl_start
        rest = {a: rest_time(emu.control.trace(a, t_stop - 0.05), t_stop, t_resume) for a in ("left", "right")}
        print(f"ur_rtde {fault}/{arm}: at rest "
              f"{', '.join(f'{a} {(t - t_stop) * 1e3:.0f} ms' if t else f'{a} never' for a, t in rest.items())} "
              f"after the stop; recovery resumed {t_resume - t_stop:.2f} s after it")
        assert all(t is not None and t - t_stop < 1.0 for t in rest.values())
        assert res.completed and res.recoveries >= 1
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        done = [r for r in res.runs if r.completed and r.label == "carry"]
        dp, dr = carry_errors(emu, c.kin, type(res)(True, done, [], 0), task.rel)
        print(f"ur_rtde {fault}/{arm}: resumed carry relative pose error max {dp.max() * 1e3:.3f} mm, "
              f"p95 {np.percentile(dp, 95) * 1e3:.3f} mm")
        assert len(dp) > 100 and np.percentile(dp, 95) < UR_RTDE_P95 and dp.max() < 1e-2  # as test_controller_urrtde
    finally:
        c.close()


def _ur_rtde_cell(start_emulator):
    """A fresh UR10e cell and a connected controller on the ur_rtde backend."""
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    c = controller_for(emu, "ur10e", backend="ur_rtde", stale_after=0.25)
    c.connect()
    return emu, c


def test_servo_targets_across_a_dropped_rtde_link_never_hang(start_emulator) -> None:
    """ur_rtde across a cut RTDE link: each servo target returns (or raises HalError) within a
    second, never hangs. ur_rtde's control interface then reconnects forever (urrtde_control), so
    the backend reports the control link down until start_control has replaced it; the receive
    interface reconnects by itself."""
    emu, c = _ur_rtde_cell(start_emulator)
    try:
        b = c.backends[0]
        q = c.q()[:6]
        emu.control.add_fault({"kind": "disconnect", "arm": "left", "channel": "rtde", "mode": "rst"})
        t0 = time.perf_counter()
        calls, errors = [], []
        while time.perf_counter() - t0 < 2.0:
            t1 = time.perf_counter()
            try:
                b.write(q)
            except HalError as e:
                errors.append(str(e))
            calls.append(time.perf_counter() - t1)
            time.sleep(0.002)
        print(f"ur_rtde, RTDE cut: {len(calls)} servo targets, slowest call {max(calls) * 1e3:.0f} ms, "
              f"{len(errors)} HalErrors ({errors[:1]}); control link {b.control_link}, state link {b.state_link}")
        assert max(calls) < 1.0
        assert not b.control_link  # a dropped control interface is no link, whatever its flapping script shows
        first = b.ctrl
        b.start_control()
        assert b.ctrl is not first and not first.alive  # replaced, the old process killed
        end = time.monotonic() + 5.0
        while not (b.control_link and b.state_link) and time.monotonic() < end:
            time.sleep(0.05)
        assert b.control_link and b.state_link
        b.write(q)
        st0 = c.sync.latest(0)
        time.sleep(0.1)
        assert c.sync.latest(0).seq > st0.seq  # states flow again
    finally:
        c.close()


def test_a_crashed_control_process_is_a_failed_call_not_a_crashed_controller(start_emulator) -> None:
    """ur_rtde's control interface runs in a child process (controller/hal/urrtde_control.py):
    a segfault there ends the child only; the backend sees a failed call and no control link,
    and start_control brings a fresh one."""
    import signal

    emu, c = _ur_rtde_cell(start_emulator)
    try:
        b = c.backends[0]
        q = c.q()[:6]
        b.write(q)
        child = b.ctrl
        child._proc.send_signal(signal.SIGSEGV)
        child._proc.wait(5.0)
        with pytest.raises(HalError):
            b.write(q)
        assert not b.control_link and b.state_link
        b.start_control()
        assert b.ctrl is not child and b.control_link
        b.write(q)
    finally:
        c.close()
