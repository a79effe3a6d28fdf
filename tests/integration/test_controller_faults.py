"""Network faults on one arm of a UR10e cell mid-carry (own backend, lockstep clock): the supervisor
names the arm and the kind, both arms' braking is over within their braking time plus one cycle of
the news (so the other arm's hold went out at once), the recovery completes the carry and the
resumed carry keeps the relative pose; the same bounds as the scenario library's, which has the
mirror cases (rtde_disconnect_right, command_stall_left).

Faults: the RTDE link dropped (``disconnect``), the robot program's command socket stalled (the
robot-side read timeout stops that arm by itself), 50 ms of added latency on the RTDE output and
the command socket (states older than the supervisor's default 40 ms ``stale_after``). The real-time
figures (reaction in host time, stop times on a loaded host) are bench/controller_faults.py's.
"""

from __future__ import annotations

import pytest
from urhil.scenarios.base import Scenario
from urhil.scenarios.library import CMD_SOCKET, HOLD, stop_and_recover
from urhil.scenarios.runner import format_report, run

pytestmark = pytest.mark.integration
LATENCY = 0.05  # s

SCENARIOS = [
    Scenario("rtde_disconnect_left", "the left arm's RTDE connection closed (FIN) mid-carry",
             ({"kind": "disconnect", "arm": "left", "channel": "rtde", "mode": "fin"},),
             stop_and_recover("left", {"rtde_link", "stale"}, {"left": HOLD, "right": HOLD}, kind="disconnect")),
    Scenario("command_stall_right", "the right robot program's command socket stalls for 1 s",
             ({"kind": "stall", "arm": "right", "channel": CMD_SOCKET, "duration": 1.0},),
             stop_and_recover("right", {"program", "control_link", "stale"}, {"left": HOLD, "right": HOLD},
                              kind="stall")),
    # The right arm's states arrive 50 ms late: stale past the default 40 ms; its program's commands
    # 50 ms late too (below its 100 ms read timeout). The left arm's stream goes on. (RTDE from the
    # arm only: the lockstep cell waits for the controller's answer to each state, which a delay
    # toward the arm would hold back for 25 cycles, each then let go by the cell's stall limit.)
    Scenario("latency_50ms_right", "50 ms of latency on the right arm's RTDE output and command socket for 1.5 s",
             ({"kind": "latency", "arm": "right", "channel": "rtde", "direction": "from_arm", "delay": LATENCY,
               "duration": 1.5},
              {"kind": "latency", "arm": "right", "channel": CMD_SOCKET, "delay": LATENCY, "duration": 1.5}),
             # the news is the last state seen, 50 ms before the stale limit acts; the right arm's
             # hold then waits 50 ms on its command socket (measured: left 178 ms, right 228 ms)
             stop_and_recover("right", {"stale"}, {"left": HOLD, "right": HOLD}, kind="latency",
                              delay={"left": LATENCY, "right": 2 * LATENCY}),
             stale_after=None),
]


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_network_fault_mid_carry(scenario: Scenario) -> None:
    rep = run(scenario, seed=1, attempts=1)  # lockstep: a void run is a finding, not repeated
    print("\n" + format_report(rep))
    failed = [f"{v['name']}: {v['figure']}" for v in rep["oracles"] if not v["ok"]]
    assert not failed, "\n".join(failed)
