"""MuJoCo physics of a whole cell (all arms in one world).

The controller side writes servo references (q_ref, qd_ref) per arm and advances the world
by n physics steps in one call (mj_step with nstep: the Python overhead per call is larger
than a 2-arm physics step, so batch the steps between controller updates). Readers get
copies of the per-arm joint state; arm joints and actuators are contiguous slices because
models.mjcf emits each arm as one block.

After mj_step, MuJoCo's derived quantities (site poses, contacts, forces) still describe
the state at the start of the last step; readers of poses and contacts run one mj_forward
lazily (once per step batch, only if asked) so that they match q() and qd(). mj_forward
does not touch the integration state, so reading does not change the trajectory.
Torques and accelerations are what the last step() applied (recomputing them at the new
state with the old references would report a phantom kp * dt * qd lag torque):
actuator_torque() is the clamped servo torque of the last physics step, qdd() the mean
acceleration over the last step() call.

Scene objects are given at construction; add_object() and remove_object() rebuild the model
and carry the state (joint positions, velocities, servo references, mocap poses, time) over by
name. Kinematic objects (mocap bodies) and free ones move without a rebuild: set_object_pose().
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray
from urhil.models.cell import CellDescription
from urhil.models.mjcf import (
    DEFAULT_KP,
    DEFAULT_KV,
    DEFAULT_TIMESTEP,
    PLATE_BODY,
    SCENE_BODY,
    TABLE_BODY,
    SceneObject,
    cell_mjcf,
)
from urhil.models.params import get_params

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Contact:
    body1: str
    body2: str
    owner1: str  # arm name, or "table" / "base" / "scene" / "world"
    owner2: str
    force: float  # normal force magnitude [N]
    pos: tuple[float, float, float]  # world frame
    dist: float  # signed distance (negative = penetration)

    @property
    def arms(self) -> tuple[str, ...]:
        """Arm names involved (one for self-contact or arm-environment, two for arm-arm)."""
        return tuple(dict.fromkeys(o for o in (self.owner1, self.owner2) if o not in _NON_ARM))

    @property
    def arm1(self) -> str | None:
        """owner1 if it is an arm, else None."""
        return None if self.owner1 in _NON_ARM else self.owner1

    @property
    def arm2(self) -> str | None:
        return None if self.owner2 in _NON_ARM else self.owner2


_NON_ARM = frozenset({"table", "base", "scene", "world"})


@dataclass(frozen=True)
class _ArmIndex:
    qpos: slice
    dof: slice
    ctrl_pos: slice
    ctrl_vel: slice
    site_base: int
    site_tool0: int


class CellPhysics:
    def __init__(self, cell: CellDescription, timestep: float = DEFAULT_TIMESTEP,
                 objects: Sequence[SceneObject] = (), kp: float | Sequence[float] = DEFAULT_KP,
                 kv: float | Sequence[float] = DEFAULT_KV) -> None:
        self.cell = cell
        self.timestep = timestep
        self.objects: tuple[SceneObject, ...] = tuple(objects)
        self._kp, self._kv = kp, kv
        self._build()

    # --- construction ------------------------------------------------------------------------

    def _build(self) -> None:
        m = mujoco.MjModel.from_xml_string(cell_mjcf(self.cell, self.timestep, self.objects, self._kp, self._kv))
        self.model = m
        self.data = mujoco.MjData(m)
        self._arms: dict[str, _ArmIndex] = {}
        for arm in self.cell.arms:
            params = get_params(arm.model)
            names = [arm.prefix + n for n in params.joint_names]
            qadr = [int(m.joint(n).qposadr[0]) for n in names]
            dadr = [int(m.joint(n).dofadr[0]) for n in names]
            apos = [m.actuator(n + "_pos").id for n in names]
            avel = [m.actuator(n + "_vel").id for n in names]
            self._arms[arm.name] = _ArmIndex(
                _contiguous(qadr), _contiguous(dadr), _contiguous(apos), _contiguous(avel),
                m.site(arm.prefix + "base").id, m.site(arm.prefix + "tool0").id,
            )
        # Owner of every body, via its top-level ancestor.
        root_owner = {PLATE_BODY: "base", TABLE_BODY: "table", SCENE_BODY: "scene"}
        root_owner |= {o.name: "scene" for o in self.objects}
        root_owner |= {arm.prefix + "base_link": arm.name for arm in self.cell.arms}
        self._body_owner = [
            "world" if b == 0 else root_owner.get(m.body(int(m.body_rootid[b])).name, "world")
            for b in range(m.nbody)
        ]
        self._body_names = [m.body(b).name for b in range(m.nbody)]
        self._force6 = np.zeros(6)
        self._vel6 = np.zeros(6)
        self._tool_body = {a.name: m.body(a.prefix + "wrist_3_link").id for a in self.cell.arms}
        self._stale = True
        self._qvel0 = np.zeros(m.nv)  # qvel before the last step() call
        self._dt_last = self.timestep  # duration of the last step() call
        self._tau = np.zeros(m.nv)  # last step's qfrc_actuator, saved before mj_forward
        # Servos hold the initial pose.
        for idx in self._arms.values():
            self.data.ctrl[idx.ctrl_pos] = self.data.qpos[idx.qpos]
        self._pos_ids = np.concatenate([np.arange(i.ctrl_pos.start, i.ctrl_pos.stop) for i in self._arms.values()])
        self._ref0 = self.data.ctrl[self._pos_ids].copy()  # position reference at the last step() end
        self._sync(reset=slice(None))

    def _sync(self, reset: slice | None = None) -> None:
        """Recompute derived quantities for the current state (see the module docstring).

        `reset` dofs were just teleported: their torque becomes the one holding the new state
        and their acceleration zero.
        """
        d = self.data
        if self._stale:
            self._tau[:] = d.qfrc_actuator  # the last step's, about to be overwritten
        mujoco.mj_forward(self.model, d)
        self._stale = False
        if reset is not None:
            self._tau[reset] = d.qfrc_actuator[reset]
            self._qvel0[reset] = d.qvel[reset]

    def _fresh(self) -> None:
        if self._stale:
            self._sync()

    def _rebuild(self, objects: tuple[SceneObject, ...]) -> None:
        """Rebuild with these objects; joint state, servo references, kinematic object poses
        and time carry over by name."""
        m_old, d_old = self.model, self.data
        saved = {}
        for j in range(m_old.njnt):
            qa, da = int(m_old.jnt_qposadr[j]), int(m_old.jnt_dofadr[j])
            nq, nv = {0: (7, 6), 1: (4, 3)}.get(int(m_old.jnt_type[j]), (1, 1))
            saved[m_old.joint(j).name] = (d_old.qpos[qa : qa + nq].copy(), d_old.qvel[da : da + nv].copy())
        ctrl = {m_old.actuator(a).name: float(d_old.ctrl[a]) for a in range(m_old.nu)}
        mocap = {m_old.body(b).name: (d_old.mocap_pos[k].copy(), d_old.mocap_quat[k].copy())
                 for b in range(m_old.nbody) if (k := int(m_old.body_mocapid[b])) >= 0}
        t = float(d_old.time)
        old, self.objects = self.objects, objects
        try:
            self._build()
        except Exception:  # a bad object (a name clash): the world stays as it was
            self.objects = old
            raise
        m, d = self.model, self.data
        for name, (qp, qv) in saved.items():
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:  # a removed object's freejoint
                continue
            qa, da = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
            d.qpos[qa : qa + len(qp)] = qp
            d.qvel[da : da + len(qv)] = qv
        for name, c in ctrl.items():
            d.ctrl[m.actuator(name).id] = c
        for name, (p, q) in mocap.items():
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if b >= 0 and (k := int(m.body_mocapid[b])) >= 0:
                d.mocap_pos[k], d.mocap_quat[k] = p, q
        d.time = t
        self._sync(reset=slice(None))

    # --- scene objects -----------------------------------------------------------------------
    # Adding or removing one rebuilds the model (~tens of ms); moving a kinematic (mocap) or
    # free one only writes its pose.

    def add_object(self, obj: SceneObject) -> None:
        """Rebuild with one more object; joint state, servo references and time carry over."""
        if any(o.name == obj.name for o in self.objects):
            raise ValueError(f"an object named {obj.name!r} exists already")
        self._rebuild((*self.objects, obj))

    def remove_object(self, name: str) -> None:
        self.object(name)
        self._rebuild(tuple(o for o in self.objects if o.name != name))

    def object(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"no object {name!r}; objects: {sorted(o.name for o in self.objects)}")

    def object_pose(self, name: str) -> tuple[Array, Array]:
        """Current world position and quaternion (w, x, y, z) of an object."""
        self.object(name)
        self._fresh()
        b = self.model.body(name).id
        return self.data.xpos[b].copy(), self.data.xquat[b].copy()

    def set_object_pose(self, name: str, pos: Sequence[float], quat: Sequence[float],
                        sync: bool = True) -> None:
        """Place a kinematic object (mocap pose) or teleport a free one (at rest). ``sync``
        recomputes poses and contacts now; the cycle's own updates skip that, since the physics
        step that follows does it."""
        o = self.object(name)
        m, d = self.model, self.data
        b = m.body(name).id
        reset = None
        if o.kinematic:
            k = int(m.body_mocapid[b])
            d.mocap_pos[k], d.mocap_quat[k] = pos, quat
        elif o.mass is not None:
            j = m.joint(f"{name}_free")
            qa, da = int(j.qposadr[0]), int(j.dofadr[0])
            d.qpos[qa : qa + 3], d.qpos[qa + 3 : qa + 7] = pos, quat
            d.qvel[da : da + 6] = 0.0
            reset = slice(da, da + 6)
        else:
            raise ValueError(f"object {name!r} is static; add it with kinematic true to move it")
        if sync:
            self._sync(reset=reset)

    def cast_rays(self, origin: Array, dirs: Array, geomgroup: NDArray[np.uint8] | None, cutoff: float,
                  dist: Array, geomid: NDArray[np.int32]) -> None:
        """Unit rays ``dirs`` (n, 3) from ``origin`` against the current state (one C call):
        ``dist`` gets each ray's range (-1: nothing within ``cutoff``), ``geomid`` the geom hit.
        Only geoms of the groups set in ``geomgroup`` (None: all) are seen."""
        self._fresh()
        n = len(dirs)
        if n:
            mujoco.mj_multiRay(self.model, self.data, origin, dirs.reshape(-1), geomgroup, 1, -1,
                               geomid, dist, None, n, cutoff)

    # --- control and stepping ----------------------------------------------------------------

    @property
    def arms(self) -> tuple[str, ...]:
        return tuple(self._arms)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def set_servo(self, arm: str, q_ref: Array | Sequence[float], qd_ref: Array | Sequence[float]) -> None:
        idx = self._arms[arm]
        self.data.ctrl[idx.ctrl_pos] = q_ref
        self.data.ctrl[idx.ctrl_vel] = qd_ref

    def step(self, n: int = 1) -> None:
        """Advance n physics steps (one C call)."""
        self._qvel0[:] = self.data.qvel
        d, ids = self.data, self._pos_ids
        target = d.ctrl[ids].copy()
        if n == 1:
            mujoco.mj_step(self.model, d, 1)
        else:
            # A controller updates its reference once per cycle; the joint drives interpolate it
            # over the physics substeps, so velocity and torque stay smooth within the cycle.
            start = self._ref0
            for i in range(1, n + 1):
                d.ctrl[ids] = start + (target - start) * (i / n)
                mujoco.mj_step(self.model, d, 1)
        self._ref0 = target
        self._dt_last = n * self.timestep
        self._stale = True  # qfrc_actuator now holds the last substep's torque

    def set_q(self, arm: str, q: Array | Sequence[float]) -> None:
        """Teleport an arm (zero velocity, servo holding there) and recompute derived state."""
        idx = self._arms[arm]
        self.data.qpos[idx.qpos] = q
        self.data.qvel[idx.dof] = 0.0
        self.data.qacc_warmstart[idx.dof] = 0.0
        self.data.ctrl[idx.ctrl_pos] = q
        self._ref0 = self.data.ctrl[self._pos_ids].copy()
        self.data.ctrl[idx.ctrl_vel] = 0.0
        self._sync(reset=idx.dof)

    # --- per-arm readers (copies) ------------------------------------------------------------

    def q(self, arm: str) -> Array:
        return self.data.qpos[self._arms[arm].qpos].copy()

    def qd(self, arm: str) -> Array:
        return self.data.qvel[self._arms[arm].dof].copy()

    def qdd(self, arm: str) -> Array:
        """Mean joint acceleration over the last step() call (zero right after set_q)."""
        dof = self._arms[arm].dof
        return (self.data.qvel[dof] - self._qvel0[dof]) / self._dt_last

    def actuator_torque(self, arm: str) -> Array:
        """Servo torque at the joints in the last physics step, after the +-effort clamp
        (gravity compensation included)."""
        src = self.data.qfrc_actuator if self._stale else self._tau
        return src[self._arms[arm].dof].copy()

    def bias_torque(self, arm: str) -> Array:
        """Gravity + Coriolis/centrifugal torques C(q, qd) qd + g(q)."""
        self._fresh()
        return self.data.qfrc_bias[self._arms[arm].dof].copy()

    def servo_reference(self, arm: str) -> tuple[Array, Array]:
        idx = self._arms[arm]
        return self.data.ctrl[idx.ctrl_pos].copy(), self.data.ctrl[idx.ctrl_vel].copy()

    # --- frames ------------------------------------------------------------------------------

    def _site_pose(self, sid: int) -> Array:
        t = np.eye(4)
        t[:3, :3] = self.data.site_xmat[sid].reshape(3, 3)
        t[:3, 3] = self.data.site_xpos[sid]
        return t

    def site_pose_world(self, name: str) -> Array:
        self._fresh()
        return self._site_pose(self.model.site(name).id)

    def tool0_in_base(self, arm: str) -> Array:
        """tool0 in the arm's UR 'Base' frame (what the controller reports as the TCP pose)."""
        self._fresh()
        idx = self._arms[arm]
        rb = self.data.site_xmat[idx.site_base].reshape(3, 3)
        rt = self.data.site_xmat[idx.site_tool0].reshape(3, 3)
        t = np.eye(4)
        t[:3, :3] = rb.T @ rt
        t[:3, 3] = rb.T @ (self.data.site_xpos[idx.site_tool0] - self.data.site_xpos[idx.site_base])
        return t

    def tool0_twist_in_base(self, arm: str) -> Array:
        """tool0's linear and angular velocity (vx, vy, vz, wx, wy, wz) in the arm's Base frame."""
        self._fresh()
        idx = self._arms[arm]
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, idx.site_tool0,
                                 self._vel6, 0)
        rb = self.data.site_xmat[idx.site_base].reshape(3, 3)
        out = np.empty(6)
        out[:3] = rb.T @ self._vel6[3:]
        out[3:] = rb.T @ self._vel6[:3]
        return out

    def tool0_jacobian_in_base(self, arm: str) -> Array:
        """6x6 Jacobian of tool0 (linear rows, then angular) in the arm's Base axes."""
        self._fresh()
        idx = self._arms[arm]
        jp = np.zeros((3, self.model.nv))
        jr = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jp, jr, idx.site_tool0)
        rb = self.data.site_xmat[idx.site_base].reshape(3, 3)
        return np.vstack([rb.T @ jp[:, idx.dof], rb.T @ jr[:, idx.dof]])

    def tool_wrench_in_base(self, arm: str) -> Array:
        """External wrench on the tool (contacts on wrist_3 and what hangs off it), as the
        controller reports ``actual_TCP_force``: (Fx, Fy, Fz, Mx, My, Mz) in the arm's Base
        axes, moments about tool0. Zero without contacts (cheap: no contact, no work)."""
        out = np.zeros(6)
        d = self.data
        if d.ncon == 0:
            return out
        self._fresh()
        m = self.model
        idx = self._arms[arm]
        tool = self._tool_body[arm]
        p_tool = d.site_xpos[idx.site_tool0]
        f6 = self._force6
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if tool not in (b1, b2):
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            frame = c.frame.reshape(3, 3)  # rows: contact normal (from geom1 to geom2), tangents
            f_world = frame.T @ f6[:3]  # force of geom1 on geom2
            if b1 == tool:
                f_world = -f_world  # the force on the tool
            out[:3] += f_world
            out[3:] += np.cross(c.pos - p_tool, f_world)
        rb = d.site_xmat[idx.site_base].reshape(3, 3)
        out[:3] = rb.T @ out[:3]
        out[3:] = rb.T @ out[3:]
        return out

    # --- contacts ----------------------------------------------------------------------------

    def contacts(self) -> list[Contact]:
        self._fresh()
        m, d = self.model, self.data
        out = []
        f6 = self._force6
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            mujoco.mj_contactForce(m, d, i, f6)
            out.append(Contact(
                self._body_names[b1], self._body_names[b2], self._body_owner[b1], self._body_owner[b2],
                abs(float(f6[0])), (float(c.pos[0]), float(c.pos[1]), float(c.pos[2])), float(c.dist),
            ))
        return out


def _contiguous(ids: list[int]) -> slice:
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise RuntimeError(f"expected contiguous indices, got {ids}")
    return slice(ids[0], ids[0] + len(ids))
