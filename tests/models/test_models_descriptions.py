"""Generated URDF (Pinocchio) and MJCF (MuJoCo) against each other and the numpy DH."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from urhil.models.cell import ArmMount, CellDescription, dual_cell, linear_cell
from urhil.models.kinematics import fk
from urhil.models.mjcf import DEFAULT_KP, DEFAULT_KV, SceneObject, cell_mjcf
from urhil.models.params import HOME_Q, UR10, UR10E, get_params
from urhil.models.urdf import arm_urdf, cell_urdf

MODELS = ["ur10", "ur10e"]
MIXED = CellDescription((ArmMount("left", "ur10", (-0.5, 0.0, 0.0)),
                         ArmMount("right", "ur10e", (0.6, 0.1, 0.05), (0.0, 0.0, 0.7))))


class Pair:
    """Pinocchio (from the cell URDF) and MuJoCo (from the cell MJCF) of one cell."""

    def __init__(self, cell: CellDescription) -> None:
        self.cell = cell
        self.pm = pin.buildModelFromXML(cell_urdf(cell))
        self.pd = self.pm.createData()
        self.mm = mujoco.MjModel.from_xml_string(cell_mjcf(cell))
        self.md = mujoco.MjData(self.mm)
        names = [a.prefix + j for a in cell.arms for j in get_params(a.model).joint_names]
        self.pin_q = np.array([self.pm.joints[self.pm.getJointId(n)].idx_q for n in names])
        self.pin_v = np.array([self.pm.joints[self.pm.getJointId(n)].idx_v for n in names])
        self.mj_q = np.array([self.mm.joint(n).qposadr[0] for n in names])
        self.mj_v = np.array([self.mm.joint(n).dofadr[0] for n in names])

    def set(self, q: np.ndarray, v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        v = np.zeros_like(q) if v is None else v
        qp, vp = np.zeros(self.pm.nq), np.zeros(self.pm.nv)
        qp[self.pin_q], vp[self.pin_v] = q, v
        self.md.qpos[self.mj_q], self.md.qvel[self.mj_v] = q, v
        mujoco.mj_forward(self.mm, self.md)
        pin.framesForwardKinematics(self.pm, self.pd, qp)
        return qp, vp

    def pin_frame(self, name: str) -> np.ndarray:
        return self.pd.oMf[self.pm.getFrameId(name)].homogeneous

    def mj_site(self, name: str) -> np.ndarray:
        s = self.mm.site(name).id
        t = np.eye(4)
        t[:3, :3] = self.md.site_xmat[s].reshape(3, 3)
        t[:3, 3] = self.md.site_xpos[s]
        return t


def _rot_err(a: np.ndarray, b: np.ndarray) -> float:
    c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c))) if c < 1 - 1e-12 else float(np.linalg.norm(a[:3, :3] - b[:3, :3]))


@pytest.mark.parametrize("cell", [dual_cell("ur10"), dual_cell("ur10e"), MIXED], ids=["ur10", "ur10e", "mixed"])
def test_mujoco_vs_pinocchio_vs_dh_fk(cell: CellDescription) -> None:
    pair = Pair(cell)
    rng = np.random.default_rng(5)
    worst_pos = worst_rot = worst_dh = 0.0
    for k in range(1000):
        q = np.zeros(6 * len(cell.arms)) if k == 0 else rng.uniform(-2 * np.pi, 2 * np.pi, 6 * len(cell.arms))
        pair.set(q)
        for i, arm in enumerate(cell.arms):
            p = arm.prefix
            for frame in ("tool0", "flange", "ft_frame", "base"):
                a, b = pair.pin_frame(p + frame), pair.mj_site(p + frame)
                worst_pos = max(worst_pos, float(np.abs(a[:3, 3] - b[:3, 3]).max()))
                worst_rot = max(worst_rot, _rot_err(a, b))
            dh = fk(get_params(arm.model), q[6 * i : 6 * i + 6])
            for t in (np.linalg.inv(pair.pin_frame(p + "base")) @ pair.pin_frame(p + "tool0"),
                      np.linalg.inv(pair.mj_site(p + "base")) @ pair.mj_site(p + "tool0")):
                worst_dh = max(worst_dh, float(np.abs(t[:3, 3] - dh[:3, 3]).max()), _rot_err(t, dh))
    assert worst_pos <= 1e-12 and worst_rot <= 1e-12  # the same numbers through two loaders
    assert worst_dh <= 1e-9  # the URDF's 1e-11 / 1.570796327 artefacts cost ~3e-10


@pytest.mark.parametrize("model", MODELS)
def test_arm_urdf_single(model: str) -> None:
    p = get_params(model)
    m = pin.buildModelFromXML(arm_urdf(p, prefix="x_"))
    d = m.createData()
    assert [m.names[i] for i in range(1, m.njoints)] == ["x_" + n for n in p.joint_names]
    assert np.allclose(m.effortLimit, p.effort) and np.allclose(m.velocityLimit, p.qd_max)
    assert np.allclose(m.upperPositionLimit, p.ros_q_max)
    for frame in ("x_base_link", "x_base_link_inertia", "x_ft_frame", "x_base", "x_flange", "x_tool0"):
        assert m.existFrame(frame)
    assert sum(i.mass for i in m.inertias) == pytest.approx(p.total_mass)
    pin.framesForwardKinematics(m, d, np.array(HOME_Q))
    t = np.linalg.inv(d.oMf[m.getFrameId("x_base")].homogeneous) @ d.oMf[m.getFrameId("x_tool0")].homogeneous
    assert np.abs(t - fk(p, HOME_Q)).max() < 1e-9
    # tool0 coincides with wrist_3_link in this layout.
    w3 = d.oMf[m.getFrameId("x_wrist_3_link")].homogeneous
    assert np.abs(w3 - d.oMf[m.getFrameId("x_tool0")].homogeneous).max() < 1e-12


@pytest.mark.parametrize("cell", [dual_cell("ur10"), dual_cell("ur10e"), MIXED], ids=["ur10", "ur10e", "mixed"])
def test_dynamics_mujoco_vs_pinocchio(cell: CellDescription) -> None:
    pair = Pair(cell)
    rng = np.random.default_rng(11)
    arm_dofs = np.zeros(pair.mm.nv, dtype=bool)
    arm_dofs[pair.mj_v] = True
    for _ in range(200):
        n = 6 * len(cell.arms)
        q, v = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n)
        qp, vp = pair.set(q)
        mfull = np.zeros((pair.mm.nv, pair.mm.nv))
        mujoco.mj_fullM(pair.mm, pair.md, mfull)
        m_mj = mfull[np.ix_(pair.mj_v, pair.mj_v)] - np.diag(pair.mm.dof_armature[pair.mj_v])
        m_pin = pin.crba(pair.pm, pair.pd, qp)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        assert np.abs(m_mj - m_pin[np.ix_(pair.pin_v, pair.pin_v)]).max() < 1e-10
        g_pin = pin.computeGeneralizedGravity(pair.pm, pair.pd, qp)[pair.pin_v]
        assert np.abs(pair.md.qfrc_bias[pair.mj_v] - g_pin).max() < 1e-9
        assert np.abs(g_pin).max() > 1.0  # not trivially zero
        qp, vp = pair.set(q, v)
        c_pin = pin.rnea(pair.pm, pair.pd, qp, vp, np.zeros(pair.pm.nv))[pair.pin_v]
        assert np.abs(pair.md.qfrc_bias[pair.mj_v] - c_pin).max() < 1e-9


@pytest.mark.parametrize("model", MODELS)
def test_mjcf_structure(model: str) -> None:
    p = get_params(model)
    cell = dual_cell(model)
    m = mujoco.MjModel.from_xml_string(cell_mjcf(cell, timestep=0.002))
    assert m.opt.timestep == 0.002
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert np.allclose(m.opt.gravity, (0, 0, -9.81))
    for name in ("dual_base", "table", "scene"):
        assert m.body(name).id > 0
    # Plate top at z = 0.
    g = m.geom("dual_base_geom")
    assert m.body("dual_base").pos[2] + g.size[2] == pytest.approx(0.0)
    arm_mass = 0.0
    for arm in cell.arms:
        pre = arm.prefix
        for s in ("tool0", "base", "flange", "ft_frame"):
            assert m.site(pre + s).id >= 0
        for j, jn in enumerate(p.joint_names):
            jnt = m.joint(pre + jn)
            assert m.jnt_actfrcrange[jnt.id].tolist() == [-p.effort[j], p.effort[j]] and m.jnt_actfrclimited[jnt.id]
            assert m.jnt_actgravcomp[jnt.id] == 1
            assert m.dof_armature[jnt.dofadr[0]] > 0
            assos = m.actuator(pre + jn + "_pos")
            assert assos.gainprm[0] == DEFAULT_KP[j] and assos.biasprm[1] == -DEFAULT_KP[j]
            vel = m.actuator(pre + jn + "_vel")
            assert vel.gainprm[0] == DEFAULT_KV[j] and vel.biasprm[2] == -DEFAULT_KV[j]
        for ln in p.link_names:
            assert m.body_gravcomp[m.body(pre + ln).id] == 1.0
        arm_mass += sum(m.body_mass[b] for b in range(m.nbody)
                        if m.body(b).name.startswith(pre) and m.body(b).name != pre + "base_link")
    assert arm_mass == pytest.approx(2 * p.total_mass)
    # Exclusions: base/plate vs shoulder and base vs upper arm, per arm.
    excl = {(int(s) >> 16, int(s) & 0xFFFF) for s in m.exclude_signature}
    for arm in cell.arms:
        bi, sh, ua = (m.body(arm.prefix + n).id for n in ("base_link_inertia", "shoulder_link", "upper_arm_link"))
        plate = m.body("dual_base").id
        for a, b in ((bi, sh), (bi, ua), (plate, sh)):
            assert (min(a, b), max(a, b)) in excl
    # Actuators: per arm 6 position then 6 velocity, contiguous.
    names = [m.actuator(i).name for i in range(m.nu)]
    assert names[:6] == [f"left_{j}_pos" for j in p.joint_names]
    assert names[6:12] == [f"left_{j}_vel" for j in p.joint_names]


def test_mjcf_cells_compile() -> None:
    for cell in (linear_cell("ur10", 1), linear_cell("ur10e", 3), MIXED, dual_cell(table=False)):
        m = mujoco.MjModel.from_xml_string(cell_mjcf(cell))
        assert m.nu == 12 * len(cell.arms) and m.nq == 6 * len(cell.arms)
        assert (m.body("table").id if cell.table else -1) != 0
    with pytest.raises(KeyError):
        mujoco.MjModel.from_xml_string(cell_mjcf(dual_cell(table=False))).body("table")


def test_mjcf_gains_override() -> None:
    m = mujoco.MjModel.from_xml_string(cell_mjcf(dual_cell(), kp=[1, 2, 3, 4, 5, 6], kv=7.0))
    assert m.actuator("right_wrist_3_joint_pos").gainprm[0] == 6
    assert m.actuator("right_elbow_joint_vel").gainprm[0] == 7
    with pytest.raises(ValueError):
        cell_mjcf(dual_cell(), kp=[1, 2])


def test_scene_objects() -> None:
    objs = [
        SceneObject("fixture", "box", (0.1, 0.1, 0.05), (0.0, 0.8, 0.05)),
        SceneObject("ball", "sphere", (0.04,), (0.2, 0.8, 0.3), mass=0.5),
        SceneObject("can", "cylinder", (0.03, 0.06), (-0.2, 0.8, 0.3), rpy=(0.0, 0.3, 0.0), mass=0.2),
    ]
    m = mujoco.MjModel.from_xml_string(cell_mjcf(dual_cell(), objects=objs))
    assert m.body_parentid[m.body("fixture").id] == m.body("scene").id
    assert m.body_parentid[m.body("ball").id] == 0 and m.body_jntnum[m.body("ball").id] == 1
    assert m.body_mass[m.body("ball").id] == pytest.approx(0.5)
    assert m.nq == 12 + 2 * 7
    for bad in (
        lambda: SceneObject("x", "cone", (1.0,), (0, 0, 0)),
        lambda: SceneObject("x", "box", (1.0, 1.0), (0, 0, 0)),
        lambda: SceneObject("x", "sphere", (-1.0,), (0, 0, 0)),
        lambda: SceneObject("x", "sphere", (1.0,), (0, 0, 0), mass=0.0),
        lambda: cell_mjcf(dual_cell(), objects=[SceneObject("table", "sphere", (0.1,), (0, 0, 1))]),
        lambda: cell_mjcf(dual_cell(), objects=[SceneObject("left_x", "sphere", (0.1,), (0, 0, 1))]),
    ):
        with pytest.raises(ValueError):
            bad()


def test_params_feed_both_generators_consistently() -> None:
    # A change to the one table shows up in both descriptions (no second copy of the numbers).
    for p in (UR10, UR10E):
        assert repr(p.dh_d[0]) in arm_urdf(p) and repr(p.dh_d[0]) in cell_mjcf(dual_cell(p.name))
        assert repr(p.links[1].mass) in arm_urdf(p) and repr(p.links[1].mass) in cell_mjcf(dual_cell(p.name))
