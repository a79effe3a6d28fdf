"""Clock estimation and the joint-state pair (pure, no network)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.controller.hal.base import ArmState
from urhil.controller.state import ClockEstimator, StateSync


def state(arm: str, seq: int, tau: float, host: float, q: float, qd: float = 0.0, **kw) -> ArmState:
    return ArmState(arm, seq, tau, host, np.full(6, q), np.full(6, qd), np.full(6, q), kw.get("robot_mode", 7),
                    kw.get("safety_mode", 1), 2, kw.get("bits", 0), 1.0)


@settings(max_examples=30, deadline=None)
@given(offset=st.floats(-1e4, 1e4), ppm=st.floats(-200, 200), seed=st.integers(0, 2**31))
def test_estimator_recovers_offset_and_drift_under_jitter(offset: float, ppm: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    est = ClockEstimator()
    for k in range(3000):
        tau = 60.0 + k * 0.002
        host = 1000.0 + (tau - 60.0) * (1 + ppm * 1e-6) + offset + 1e-4 + rng.exponential(3e-4)
        est.add(tau, host)
    tau = 60.0 + 2999 * 0.002
    truth = 1000.0 + (tau - 60.0) * (1 + ppm * 1e-6) + offset + 1e-4
    assert abs(est.to_host(tau) - truth) < 1e-4  # the lower envelope, within 0.1 ms
    assert abs(est.to_ctrl(est.to_host(tau)) - tau) < 1e-9


def test_pair_interpolates_both_arms_to_one_instant_and_flags_stale() -> None:
    sync = StateSync(["left", "right"], [0.002, 0.002])
    for k in range(200):  # right's clock is 5 s ahead; both arrive 0.1 ms after their cycle
        sync.on_state(state("left", k + 1, 60 + k * 0.002, 10 + k * 0.002 + 1e-4, k * 0.01))
        sync.on_state(state("right", k + 1, 65 + k * 0.002, 10 + k * 0.002 + 1e-4, -k * 0.01))
    t = 10 + 197.5 * 0.002 + 1e-4  # half-way between two recent cycles
    p = sync.pair(t, now=10 + 199 * 0.002 + 2e-4)
    assert p is not None
    assert np.allclose(p.q[:6], 1.975) and np.allclose(p.q[6:], -1.975)
    assert abs(p.t_ctrl[1] - p.t_ctrl[0] - 5.0) < 1e-6
    assert p.stale == (False, False)
    p = sync.pair(t, now=10 + 199 * 0.002 + 0.05)  # 25 cycles later without news
    assert p is not None and all(p.stale)


def test_a_restarted_stream_replaces_the_history() -> None:
    sync = StateSync(["left", "right"], [0.002, 0.002])
    sync.on_state(state("left", 1, 61.0, 1.0, 0.5))
    sync.on_state(state("left", 2, 60.0, 1.1, 0.7))  # timestamp went back: a new connection
    assert len(sync.history("left")) == 1 and sync.latest("left").q[0] == 0.7  # type: ignore[union-attr]


def test_a_restarted_controller_clock_resets_that_arms_estimate() -> None:
    """Right's controller restarts (timestamps from 60 s again, host time runs on): its states are
    fresh at once, with the new offset; left's estimate is kept."""
    sync = StateSync(["left", "right"], [0.002, 0.002])
    for k in range(500):
        sync.on_state(state("left", k + 1, 100 + k * 0.002, 10 + k * 0.002 + 1e-4, 0.0))
        sync.on_state(state("right", k + 1, 100 + k * 0.002, 10 + k * 0.002 + 1e-4, 0.0))
    left_clock = sync.clocks[0]
    for k in range(500, 560):  # right's clock restarted at 60 s
        sync.on_state(state("left", k + 1, 100 + k * 0.002, 10 + k * 0.002 + 1e-4, 0.0))
        sync.on_state(state("right", k + 1, 60 + (k - 500) * 0.002, 10 + k * 0.002 + 1e-4, 0.0))
    now = 10 + 559 * 0.002 + 2e-4
    assert sync.clock_resets == 1 and sync.clocks[0] is left_clock
    assert abs(sync.clocks[1].to_host(60 + 59 * 0.002) - (10 + 559 * 0.002 + 1e-4)) < 1e-6
    t = sync.common_instant()
    assert t is not None
    p = sync.pair(t, now=now)
    assert p is not None and p.stale == (False, False)
    assert abs(sync.age(1, now)) < 1e-3  # without the reset: -40 s (the old offset)
    assert abs(p.t_ctrl[1] - (60 + 59 * 0.002)) < 1e-6


def test_a_latency_step_stays_visible_as_age() -> None:
    """1 s of 50 ms added latency (a quarter of the window): the envelope keeps the clean
    offset, so the delayed states look 50 ms old (stale) instead of fresh."""
    rng = np.random.default_rng(1)
    est = ClockEstimator()
    tau = 60.0
    for k in range(3500):
        tau = 60.0 + k * 0.002
        extra = 0.05 if k >= 3000 else 0.0
        est.add(tau, 1000.0 + (tau - 60.0) * (1 + 50e-6) + 1e-4 + extra + rng.exponential(3e-4))
    truth = 1000.0 + (tau - 60.0) * (1 + 50e-6) + 1e-4
    assert abs(est.to_host(tau) - truth) < 2e-4
    assert abs(est.drift - 50e-6) < 20e-6
