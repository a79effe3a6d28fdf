"""Network faults on one arm of a UR10e cell mid-carry (own backend, real-time clock): the other
arm's stop is commanded promptly, both arms come to rest (physics trace), recovery completes.

Faults: the RTDE link dropped (``disconnect``), the robot program's command socket stalled (the
robot-side read timeout stops that arm by itself), 50 ms of added latency on RTDE and the
command socket (states older than the supervisor's ``stale_after``). Timings asserted loosely:
the machine is shared and noisy.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.integration.controller_cell import (
    carry_with_fault,
    controller_for,
    relative_errors,
    standard_carry,
)

CMD_SOCKET = "socket:urhil_cmd"  # the robot program's command socket (controller/driver/urhil_control.script)
REST_SPEED = 2e-3  # rad/s, every joint: at rest
# name -> (spec, fault kinds the supervisor may report, stale_after). A loaded shared host delays
# packages by 40 ms+ now and then: only the latency case needs the default 40 ms staleness bound.
FAULTS = {
    "rtde_disconnect": ({"kind": "disconnect", "channel": "rtde", "mode": "fin"}, {"rtde_link", "stale"}, 0.25),
    "command_stall": ({"kind": "stall", "channel": CMD_SOCKET, "duration": 1.0}, {"program", "control_link"},
                      0.25),
    "latency_50ms": ({"kind": "latency", "channel": ["rtde", CMD_SOCKET], "delay": 0.05, "duration": 1.5},
                     {"stale"}, None),
}


def rest_time(trace: list[tuple[float, list[float]]], t_from: float, t_to: float) -> float | None:
    """First controller time in [t_from, t_to] from which the arm stays at rest until t_to."""
    a = np.array([[t, *q] for t, q in trace if t_from - 0.01 <= t <= t_to])
    if len(a) < 3:
        return None
    speed = np.max(np.abs(np.diff(a[:, 1:], axis=0)), axis=1) / np.diff(a[:, 0])
    moving = np.nonzero(speed > REST_SPEED)[0]
    if len(moving) == 0:
        return float(a[0, 0])
    k = int(moving[-1]) + 1
    return float(a[k, 0]) if k < len(a) - 1 else None


CASES = [("rtde_disconnect", "left"), ("command_stall", "left"), ("command_stall", "right"),
         ("latency_50ms", "right")]


@pytest.mark.parametrize(("fault", "arm"), CASES)
def test_network_fault_mid_carry(start_emulator, fault: str, arm: str) -> None:
    spec, kinds, stale_after = FAULTS[fault]
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    c = controller_for(emu, "ur10e", stale_after=stale_after)
    c.connect()
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start, max_recoveries=10)
        res, t_inj, f = carry_with_fault(c, task, arm, lambda: emu.control.add_fault({**spec, "arm": arm}),
                                         f"{fault}/{arm}", tcp_speed=0.25, max_recoveries=10)
        other = "right" if arm == "left" else "left"
        k_other = c.names.index(other)
        print(f"{fault}/{arm}: fault {f.kind} ({f.detail}) {(f.news_at - t_inj) * 1e3:.1f} ms after "
              f"injection; {other} stop commanded {(f.stopped_at - f.news_at) * 1e3:.2f} ms after the news, "
              f"{f.other_states_between} of its states between")
        assert f.arm == arm and f.kind in kinds
        # prompt: the other arm's hold went out right after the news, well before the injected
        # fault could have run on for long (stall: the 100 ms robot-side read timeout comes first)
        assert f.stopped_at >= f.news_at and f.stopped_at - f.news_at < 0.05
        assert f.other_states_between <= 2
        assert f.stopped_at - t_inj < 1.0
        # physics: both arms at rest soon after the stop, until the recovery moved them again
        k_run = next(k for k, r in enumerate(res.runs) if r.fault is f)
        assert k_run + 1 < len(res.runs)
        t_stop = c.sync.clocks[k_other].to_ctrl(f.stopped_at)
        t_resume = res.runs[k_run + 1].t_ctrl_start
        rest = {}
        for a in ("left", "right"):
            rest[a] = rest_time(emu.control.trace(a, t_stop - 0.05), t_stop, t_resume)
            assert rest[a] is not None, f"{a} not at rest before the recovery moved it"
        print(f"{fault}/{arm}: at rest {', '.join(f'{a} {(t - t_stop) * 1e3:.0f} ms' for a, t in rest.items())} "
              f"after the stop; recovery resumed {t_resume - t_stop:.2f} s after it")
        assert all(t - t_stop < 1.0 for t in rest.values())  # type: ignore[operator]
        # recovery completed the task
        assert res.completed and res.recoveries >= 1
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        # the resumed carry kept the relative pose again (a lagging arm would break it by cm)
        done = [r for r in res.runs if r.completed and r.label == "carry"]
        assert done
        _, dp, dr = relative_errors(emu, c.kin, task.rel, done[-1].t_ctrl_start,
                                    done[-1].t_ctrl_start + done[-1].t_end)
        print(f"{fault}/{arm}: resumed carry relative pose error max {dp.max() * 1e3:.3f} mm, "
              f"{np.degrees(dr.max()):.3f} deg")
        assert len(dp) > 100 and dp.max() < 2e-3  # real time on a shared host: 1 mm is the lockstep bound
    finally:
        c.close()
