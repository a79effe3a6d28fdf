"""CellPhysics: servo holding and tracking, torque limits, contacts, frames, objects."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from urhil.emulator.physics.world import CellPhysics
from urhil.models.cell import dual_cell
from urhil.models.kinematics import fk
from urhil.models.mjcf import SceneObject
from urhil.models.params import HOME_Q, get_params

HOME = np.array(HOME_Q)
MODELS = ["ur10", "ur10e"]


@pytest.fixture(params=MODELS)
def cell_physics(request: pytest.FixtureRequest) -> CellPhysics:
    cp = CellPhysics(dual_cell(request.param))
    for arm in cp.arms:
        cp.set_q(arm, HOME)
    return cp


def test_no_contacts_at_home(cell_physics: CellPhysics) -> None:
    assert cell_physics.contacts() == []
    cell_physics.step(50)
    assert cell_physics.contacts() == []


def test_home_holds_under_gravity(cell_physics: CellPhysics) -> None:
    cp = cell_physics
    cp.step(1000)  # 2 s
    for arm in cp.arms:
        assert np.abs(cp.q(arm) - HOME).max() < 2e-3
        assert np.abs(cp.qd(arm)).max() < 1e-3
        # At rest the servo torque is the gravity load (bias torque) and not zero.
        tau, bias = cp.actuator_torque(arm), cp.bias_torque(arm)
        assert np.abs(tau - bias).max() < 1e-3
        assert abs(bias[1]) > 20.0
    assert cp.time == pytest.approx(2.0)


def test_gravity_sags_without_servo() -> None:
    # Control experiment: without servo gains and gravity compensation the arm falls.
    cp = CellPhysics(dual_cell("ur10"), kp=0.0, kv=0.0)
    cp.model.body_gravcomp[:] = 0.0
    cp.set_q("left", HOME)
    cp.step(100)
    assert np.abs(cp.q("left") - HOME).max() > 0.05


def _sine_run(cp: CellPhysics, seconds: float, amp: np.ndarray, freq: float = 0.5):
    """Smooth-start sine q = home + amp (1 - cos(w t)) on both arms, one reference per 2 ms step."""
    w = 2 * math.pi * freq
    n = round(seconds / cp.timestep)
    err = np.zeros(6)
    tau_max = np.zeros(6)
    t0 = cp.time
    for _ in range(n):
        t = cp.time - t0
        q_ref = HOME + amp * (1 - np.cos(w * t))
        qd_ref = amp * w * np.sin(w * t)
        for arm in cp.arms:
            cp.set_servo(arm, q_ref, qd_ref)
        cp.step(1)
        q_now = HOME + amp * (1 - np.cos(w * (cp.time - t0)))
        for arm in cp.arms:
            err = np.maximum(err, np.abs(cp.q(arm) - q_now))
            tau_max = np.maximum(tau_max, np.abs(cp.actuator_torque(arm)))
    return err, tau_max


def test_sine_tracking_and_torque_limits(cell_physics: CellPhysics, record_property) -> None:
    cp = cell_physics
    amp = np.array([0.25, 0.2, 0.25, 0.25, 0.25, 0.25])  # 0.5 - 0.4 rad peak to peak
    err, tau_max = _sine_run(cp, 3.0, amp)
    eff = np.array(get_params(cp.cell.arms[0].model).effort)
    record_property("max_tracking_error_rad", err.tolist())
    print(f"\nsine tracking max error per joint [mrad]: {np.round(err * 1e3, 3)}; max |tau| {np.round(tau_max, 1)}")
    assert err.max() < 5e-3
    assert np.all(tau_max <= eff + 1e-9)
    assert np.all(tau_max < eff)  # this gentle motion never saturates
    # Wrists need ~gravity + damping (a few N m); reading the torque re-evaluated at the new
    # state with the previous reference would show a phantom kp * dt * qd ~ 30 N m here.
    assert np.all(tau_max[3:] < 10.0)
    assert cp.contacts() == []


def test_torque_clamped_at_effort_limits(cell_physics: CellPhysics) -> None:
    cp = cell_physics
    eff = np.array(get_params(cp.cell.arms[0].model).effort)
    step = np.array([0.3, -0.3, 0.3, 0.3, -0.3, 0.3])  # large steps saturate every joint
    cp.set_servo("left", HOME + step, np.zeros(6))
    seen = np.zeros(6)
    for _ in range(200):
        cp.step(1)
        tau = cp.actuator_torque("left")
        assert np.all(np.abs(tau) <= eff * (1 + 1e-12))
        seen = np.maximum(seen, np.abs(tau))
    assert np.allclose(seen, eff)  # the clamp was reached, so it is what held the torque
    cp.step(1500)
    # It still gets there and comes to rest (no limit cycle of a clamped, stiff servo).
    assert np.abs(cp.q("left") - (HOME + step)).max() < 1e-4
    qd = []
    for _ in range(20):
        cp.step(1)
        qd.append(cp.qd("left"))
    assert np.abs(qd).max() < 1e-4


def test_arm_arm_contact(cell_physics: CellPhysics, record_property) -> None:
    cp = cell_physics
    # Left arm stretched out horizontally (reach ~1 m), pointing along world -y; its pan then
    # sweeps towards the right arm (world +x) standing in its home pose 1 m away.
    q0 = np.array([-math.pi / 2, -math.pi / 4, math.pi / 4, -math.pi / 2, -math.pi / 2, 0.0])
    cp.set_q("left", q0)
    assert cp.contacts() == []
    fmax, pair = 0.0, None
    for _ in range(800):  # 3.2 s at 125 Hz servo updates (4 physics steps each)
        pan = min(-math.pi / 2 + 0.5 * cp.time, 0.0)
        q, qd = q0.copy(), np.zeros(6)
        q[0], qd[0] = pan, (0.5 if pan < 0.0 else 0.0)
        cp.set_servo("left", q, qd)
        cp.step(4)
        for c in cp.contacts():
            if set(c.arms) == {"left", "right"} and c.force > fmax:
                fmax, pair = c.force, c
    record_property("arm_arm_contact_force_N", fmax)
    print(f"\narm-arm contact: max normal force {fmax:.1f} N between {pair and (pair.body1, pair.body2)}")
    assert pair is not None and fmax > 50.0
    assert {pair.owner1, pair.owner2} == {"left", "right"} == {pair.arm1, pair.arm2}
    assert pair.body1.startswith(("left_", "right_")) and pair.body2.startswith(("left_", "right_"))
    # The left pan stalled short of its target, pressing with at most its torque limit.
    assert cp.q("left")[0] < -0.02
    assert abs(cp.actuator_torque("left")[0]) <= 330.0 + 1e-9


def test_table_and_scene_contacts() -> None:
    cp = CellPhysics(dual_cell("ur10"), objects=[SceneObject("box", "box", (0.05, 0.05, 0.05), (0.5, 0.8, 0.2),
                                                             mass=1.0)])
    for arm in cp.arms:
        cp.set_q(arm, HOME)
    cp.step(500)
    cs = cp.contacts()
    assert any({c.owner1, c.owner2} == {"scene", "table"} for c in cs)
    box = [c for c in cs if "scene" in (c.owner1, c.owner2)]
    assert sum(c.force for c in box) == pytest.approx(9.81, rel=0.05)  # the box rests on the table
    assert all(c.arms == () and c.arm1 is None and c.arm2 is None for c in cs)
    # Push the left arm's tool down onto the table in front of it (pan towards world +y).
    q = np.array([math.pi / 2, -0.5, 1.6, -1.1, -math.pi / 2, 0.0])
    cp.set_servo("left", HOME, np.zeros(6))
    for k in range(1, 501):
        cp.set_servo("left", HOME + (q - HOME) * min(1.0, k / 400), np.zeros(6))
        cp.step(2)
    owners = {frozenset((c.owner1, c.owner2)) for c in cp.contacts()}
    assert frozenset(("left", "table")) in owners


def test_tool0_in_base_matches_dh(cell_physics: CellPhysics) -> None:
    cp = cell_physics
    p = get_params(cp.cell.arms[0].model)
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 6)
        cp.set_q("right", q)
        assert np.abs(cp.q("right") - q).max() == 0.0 and np.abs(cp.qd("right")).max() == 0.0
        assert np.abs(cp.tool0_in_base("right") - fk(p, q)).max() < 1e-9
    # World pose of 'base': base_link at x = +0.5 rotated pi about z.
    b = cp.site_pose_world("right_base")
    assert b[:3, 3] == pytest.approx((0.5, 0.0, 0.0))
    assert b[:3, :3] == pytest.approx(np.diag([-1.0, -1.0, 1.0]), abs=1e-15)


def test_qdd_follows_the_reference_acceleration(cell_physics: CellPhysics) -> None:
    cp = cell_physics
    amp, w = np.array([0.25, 0.2, 0.25, 0.25, 0.25, 0.25]), 2 * math.pi * 0.5
    _sine_run(cp, 1.3, amp)  # ends mid-cycle, where the reference acceleration is large
    t = cp.time
    qdd_ref = amp * w * w * np.cos(w * t)
    assert np.abs(cp.qdd("left") - qdd_ref).max() < 0.1 * np.abs(amp * w * w).max()
    assert np.abs(qdd_ref).max() > 1.0


def test_servo_reference_roundtrip(cell_physics: CellPhysics) -> None:
    cp = cell_physics
    cp.set_servo("left", HOME + 0.01, np.full(6, 0.02))
    q_ref, qd_ref = cp.servo_reference("left")
    assert np.allclose(q_ref, HOME + 0.01) and np.allclose(qd_ref, 0.02)
    assert np.allclose(cp.servo_reference("right")[0], HOME)


def test_derived_state_is_current_and_reading_does_not_perturb() -> None:
    a, b = CellPhysics(dual_cell("ur10")), CellPhysics(dual_cell("ur10"))
    p = get_params("ur10")
    rng = np.random.default_rng(8)
    for cp in (a, b):
        cp.set_q("left", HOME)
    for _ in range(100):
        q_ref = HOME + rng.uniform(-0.05, 0.05, 6)
        for cp in (a, b):
            cp.set_servo("left", q_ref, np.zeros(6))
            cp.step(3)
        # a is read every batch; b never. Poses match the current q, not the previous step's.
        assert np.abs(a.tool0_in_base("left") - fk(p, a.q("left"))).max() < 1e-9
        a.contacts()
        a.actuator_torque("left")
    assert np.array_equal(a.data.qpos, b.data.qpos) and np.array_equal(a.data.qvel, b.data.qvel)


def test_add_object_keeps_state() -> None:
    cp = CellPhysics(dual_cell("ur10e"))
    cp.set_q("left", HOME)
    cp.set_servo("left", HOME + 0.1, np.full(6, 0.05))
    cp.step(37)
    q, qd, t = cp.q("left"), cp.qd("left"), cp.time
    cp.add_object(SceneObject("cube", "box", (0.03, 0.03, 0.03), (0.0, 0.8, 0.1), mass=0.3))
    assert np.array_equal(cp.q("left"), q) and np.array_equal(cp.qd("left"), qd) and cp.time == t
    assert np.allclose(cp.servo_reference("left")[0], HOME + 0.1)
    assert cp.model.body("cube").id > 0
    cp.step(10)
    cp.add_object(SceneObject("pin", "cylinder", (0.01, 0.05), (0.3, 0.8, 0.05)))
    assert cp.model.body_parentid[cp.model.body("pin").id] == cp.model.body("scene").id
    assert [o.name for o in cp.objects] == ["cube", "pin"]


def test_step_cost_report(record_property) -> None:
    """Not a timing assert: measures and prints the cost of a 2-arm 2 ms step."""
    cp = CellPhysics(dual_cell("ur10"))
    for arm in cp.arms:
        cp.set_q(arm, HOME)
    z = np.zeros(6)
    out = {}
    for nstep in (1, 4):
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(2000 // nstep):
                cp.set_servo("left", HOME, z)
                cp.set_servo("right", HOME, z)
                cp.step(nstep)
            best = min(best, (time.perf_counter() - t0) / 2000 * 1e6)
        out[nstep] = best
    record_property("us_per_step", out)
    print(f"\n2-arm cell: {out[1]:.1f} us/step with a servo update every step, {out[4]:.1f} us/step with nstep=4")
    assert cp.contacts() == []
