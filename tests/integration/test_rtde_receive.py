"""ur_rtde's RTDEReceiveInterface against both arms of an emulated cell, in its own process."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.integration.rtde_probe import RTDEProbe
from tests.integration.wait import until

rtde_receive = pytest.importorskip("rtde_receive")

TARGETS = {
    "left": [0.4, -1.3, 1.4, -1.7, -1.4, 0.3],
    "right": [-0.4, -1.8, 1.7, -1.4, -1.7, -0.3],
}


@pytest.mark.parametrize("model,rate", [("ur10e", 500.0), ("ur10", 125.0)])
def test_actual_q_is_the_physics_state_while_both_arms_move(start_emulator, model, rate):
    emu = start_emulator("--model", model, "--boot", "running")
    dt = 1.0 / rate
    clients = {arm: rtde_receive.RTDEReceiveInterface(host, rate) for arm, host in emu.endpoints.items()}
    try:
        for arm, q in TARGETS.items():
            emu.control.move(arm, q, v=0.8, a=2.0)
        samples: dict[str, list[tuple[float, list[float]]]] = {arm: [] for arm in clients}

        def sample_until_both_arrived() -> bool:
            for arm, c in clients.items():
                # Two getters are two reads of the newest package: keep a sample only if no new
                # package arrived in between.
                t0, q, t1 = c.getTimestamp(), c.getActualQ(), c.getTimestamp()
                if t0 == t1:
                    samples[arm].append((t0, q))
            return all(got and np.max(np.abs(np.subtract(got[-1][1], TARGETS[arm]))) < 0.01
                       for arm, got in samples.items())
        until(sample_until_both_arrived, 60, "both arms sampled at their targets", poll=0.003)
        for c in clients.values():
            assert c.getRobotMode() == 7  # RUNNING
            assert c.getSafetyMode() == 1  # NORMAL
            assert c.getRuntimeState() == 1  # STOPPED: no program
            assert c.getRobotStatus() & 1  # powered
        for arm, got in samples.items():
            trace = dict((round(t / dt), q) for t, q in emu.control.trace(arm))
            moved = 0
            for t, q in got:
                k = t / dt
                assert abs(k - round(k)) < 1e-6, f"timestamp {t} is off the {dt} s tick grid"
                assert t > 40.0  # booted robot
                assert round(k) in trace, f"{arm}: no physics state at {t}"
                assert q == trace[round(k)], f"{arm} at {t}: RTDE {q} != physics {trace[round(k)]}"
                moved += q != got[0][1]
            assert moved >= 10, f"{arm} did not move while sampled"
            final = got[-1][1]
            assert np.max(np.abs(np.subtract(final, TARGETS[arm]))) < 0.01
    finally:
        for c in clients.values():
            c.disconnect()


@pytest.mark.parametrize("model,rate", [("ur10e", 500.0), ("ur10", 125.0)])
def test_every_package_is_one_cycle_later(shared_emulator, model, rate):
    emu = shared_emulator("--model", model)
    probes = {arm: RTDEProbe(host) for arm, host in emu.endpoints.items()}
    try:
        for p in probes.values():
            assert p.setup(["timestamp", "robot_mode", "safety_mode", "actual_q"], rate) == [
                "DOUBLE", "INT32", "INT32", "VECTOR6D"]
            p.start()
        for arm, p in probes.items():
            pk = [p.next_data() for _ in range(round(0.5 * rate))]  # 0.5 s of controller time
            ts = np.array([x[1] for x in pk])
            assert np.all(np.abs(np.diff(ts) - 1.0 / rate) < 1e-9), f"{arm}: gaps {np.diff(ts)[:20]}"
            assert all(x[2] == 3 and x[3] == 1 for x in pk)  # POWER_OFF, NORMAL as booted
    finally:
        for p in probes.values():
            p.close()


def test_divided_frequency_streams_every_nth_cycle(shared_emulator):
    emu = shared_emulator("--model", "ur10e")  # the cell of test_every_package_is_one_cycle_later
    p = RTDEProbe(emu.endpoints["left"])
    try:
        p.setup(["timestamp"], 100.0)
        p.start()
        ts = np.array([p.next_data()[1] for _ in range(60)])
        assert np.all(np.abs(np.diff(ts) - 0.01) < 1e-9)
        assert all(abs(t / 0.01 - round(t / 0.01)) < 1e-6 for t in ts)
    finally:
        p.close()
    assert not math.isnan(ts[0])
