"""Kinematics of the whole cell: one Pinocchio model (world -> mounts -> arms -> tool0) plus the
closed-form UR inverse kinematics of models.kinematics.

Conventions
- The controller's joint vector `q_all` holds the arms in cell order, six joints each
  (dual cell: left 0..5, right 6..11). `q` of one arm is its six joints.
- Poses are 4x4 homogeneous matrices. `frame="world"` means the cell's world frame;
  `frame="base"` the arm's UR 'Base' frame (what the robot reports as actual_TCP_pose).
- A TCP offset is the UR set_tcp pose (x, y, z, rx, ry, rz) of the TCP in tool0, or a 4x4;
  None is tool0. Each arm has an extra Pinocchio frame `<arm>_tcp` on wrist 3 that carries the
  offset of the latest call, so TCP poses and Jacobians come straight from Pinocchio.
- Jacobians are 6 x 6 with rows (v; w): linear velocity of the TCP point, then angular velocity,
  both expressed in the world axes (`frame="world"`) or the arm's Base axes (`frame="base"`).

The model is built from models.urdf.cell_urdf (never Pinocchio's MJCF loader: pin 4.1 drops a
root body's pose there). Pinocchio supplies FK and Jacobians for all arms in one pass; IK is the
analytic UR solution, with the branch nearest to a reference configuration inside the position
limits, and branch labels (shoulder, elbow, wrist) for detecting branch flips.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from urhil.models import kinematics as mk
from urhil.models.cell import CellDescription, dual_cell
from urhil.models.params import RobotParams, get_params
from urhil.models.urdf import cell_urdf

Array = NDArray[np.float64]
Frame = Literal["world", "base"]
Tcp = Sequence[float] | Array | None

_TWO_PI = 2.0 * math.pi
_SHIFTS = np.array([0.0, -_TWO_PI, _TWO_PI])
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

# Pose <-> UR (x, y, z, rx, ry, rz) with a rotation vector: the models' implementations.
pose_to_matrix = mk.pose_to_matrix
matrix_to_pose = mk.matrix_to_pose
rotvec_to_matrix = mk.rotvec_to_matrix
matrix_to_rotvec = mk.matrix_to_rotvec


_TCP_CACHE: dict[tuple[float, ...], Array | None] = {}


def tcp_matrix(tcp: Tcp) -> Array | None:
    """TCP offset as a 4x4 (None for tool0 itself). 6-vector poses are converted once and cached."""
    if tcp is None:
        return None
    if isinstance(tcp, np.ndarray) and tcp.shape == (4, 4):
        return tcp
    key = tuple(float(v) for v in np.asarray(tcp, dtype=float).ravel())
    hit = _TCP_CACHE.get(key, False)
    if hit is not False:
        return hit  # type: ignore[return-value]
    if len(key) == 16:
        m: Array | None = np.array(key).reshape(4, 4)
    elif len(key) == 6:
        m = None if not any(key) else pose_to_matrix(key)
    else:
        raise ValueError(f"TCP offset must be a 6-vector pose or a 4x4, got {len(key)} values")
    if m is not None:
        m.setflags(write=False)
    if len(_TCP_CACHE) < 64:
        _TCP_CACHE[key] = m
    return m


def inv_transform(t: Array) -> Array:
    out = np.eye(4)
    r = t[:3, :3].T
    out[:3, :3] = r
    out[:3, 3] = -r @ t[:3, 3]
    return out


def pose_error(a: Array, b: Array) -> tuple[float, float]:
    """(position error in m, rotation angle in rad) between two poses."""
    dp = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    return dp, float(np.linalg.norm(matrix_to_rotvec(a[:3, :3].T @ b[:3, :3])))


class Branch(NamedTuple):
    """UR IK branch labels, each +1 or -1 (0 exactly at the corresponding singularity).

    shoulder: side of the wrist centre along the shoulder's x axis (the two q1 roots);
    elbow: sign(sin q3) (elbow up/down); wrist: sign(sin q5) (wrist flip).
    """

    shoulder: int
    elbow: int
    wrist: int


@dataclass(frozen=True)
class ArmInfo:
    name: str
    params: RobotParams
    index: int  # position in the cell
    q_slice: slice  # into q_all
    pin_idx_q: Array  # (6,) int: where this arm's joints live in the Pinocchio q
    tool0_id: int
    tcp_id: int  # a frame on wrist 3 that follows the TCP offset of the latest call
    base_id: int
    world_T_base: Array  # the UR Base frame in world (constant: the mount is rigid)
    base_T_world: Array


class CellKinematics:
    """FK, Jacobians and IK of every arm of a cell. Not thread-safe (one pin.Data)."""

    def __init__(self, cell: CellDescription | None = None) -> None:
        self.cell = cell if cell is not None else dual_cell()
        self.model = pin.buildModelFromXML(cell_urdf(self.cell))
        tcp_ids = []
        for mount in self.cell.arms:  # TCP frames: FK and Jacobian of the TCP straight from Pinocchio
            f0 = self.model.getFrameId(mount.prefix + "tool0")
            fr = self.model.frames[f0]
            tcp_ids.append(self.model.addFrame(pin.Frame(mount.prefix + "tcp", fr.parentJoint, f0, fr.placement,
                                                         pin.FrameType.OP_FRAME)))
        self.data = self.model.createData()
        self._q = pin.neutral(self.model)
        pin.framesForwardKinematics(self.model, self.data, self._q)
        arms: list[ArmInfo] = []
        for i, mount in enumerate(self.cell.arms):
            params = get_params(mount.model)
            idx = np.array([self.model.joints[self.model.getJointId(mount.prefix + j)].idx_q
                            for j in params.joint_names], dtype=int)
            base_id = self.model.getFrameId(mount.prefix + "base")
            w_b = self.data.oMf[base_id].homogeneous.copy()
            arms.append(ArmInfo(mount.name, params, i, slice(6 * i, 6 * i + 6), idx,
                                self.model.getFrameId(mount.prefix + "tool0"), tcp_ids[i], base_id, w_b,
                                inv_transform(w_b)))
        self.arms: tuple[ArmInfo, ...] = tuple(arms)
        self._by_name = {a.name: a for a in arms}
        self.nq = 6 * len(arms)
        # True when the controller order equals Pinocchio's (then q_all is copied as a block).
        self._identity_map = bool(np.array_equal(np.concatenate([a.pin_idx_q for a in arms]),
                                                 np.arange(self.nq)))
        self._tool0_place = [self.model.frames[a.tool0_id].placement.copy() for a in arms]
        self._tcp_now: list[object] = [None] * len(arms)  # the offset each TCP frame carries now
        self._rot6 = [np.kron(np.eye(2), a.base_T_world[:3, :3]) for a in arms]  # world -> Base, (v; w)

    # --- plumbing -----------------------------------------------------------------------------

    def arm(self, arm: str | int) -> ArmInfo:
        return self.arms[arm] if isinstance(arm, int) else self._by_name[arm]

    def _load(self, q_all: Sequence[float] | Array) -> Array:
        q = np.asarray(q_all, dtype=float)
        if self._identity_map:
            self._q[: self.nq] = q
        else:
            for a in self.arms:
                self._q[a.pin_idx_q] = q[a.q_slice]
        return self._q

    def _use_tcp(self, a: ArmInfo, tcp: Tcp) -> None:
        """Point the arm's TCP frame at this offset (only touches the model when it changes)."""
        if isinstance(tcp, list):
            tcp = tuple(tcp)
        now = self._tcp_now[a.index]
        if tcp is now:
            return
        if isinstance(tcp, tuple) and isinstance(now, tuple) and tcp == now:
            return
        if isinstance(tcp, np.ndarray) and isinstance(now, np.ndarray) and np.array_equal(tcp, now):
            return
        tm = tcp_matrix(tcp)
        place = self._tool0_place[a.index] if tm is None else self._tool0_place[a.index] * pin.SE3(tm)
        self.model.frames[a.tcp_id].placement = place
        self._tcp_now[a.index] = tcp.copy() if isinstance(tcp, np.ndarray) else tcp

    def _load_arm(self, a: ArmInfo, q: Sequence[float] | Array) -> Array:
        self._q[a.pin_idx_q] = np.asarray(q, dtype=float)
        return self._q

    # --- forward kinematics -------------------------------------------------------------------

    def fk(self, arm: str | int, q: Sequence[float] | Array, tcp: Tcp = None, frame: Frame = "world") -> Array:
        """Pose of the TCP (tool0 + offset) of one arm, from Pinocchio."""
        a = self.arm(arm)
        self._use_tcp(a, tcp)
        pin.forwardKinematics(self.model, self.data, self._load_arm(a, q))
        t = pin.updateFramePlacement(self.model, self.data, a.tcp_id).homogeneous
        return a.base_T_world @ t if frame == "base" else t

    def fk_all(self, q_all: Sequence[float] | Array, tcps: Sequence[Tcp] | None = None) -> list[Array]:
        """World TCP poses of every arm in one Pinocchio pass."""
        for a in self.arms:
            self._use_tcp(a, None if tcps is None else tcps[a.index])
        pin.forwardKinematics(self.model, self.data, self._load(q_all))
        return [pin.updateFramePlacement(self.model, self.data, a.tcp_id).homogeneous for a in self.arms]

    def fk_dh(self, arm: str | int, q: Sequence[float] | Array, tcp: Tcp = None, frame: Frame = "world") -> Array:
        """The same pose from the closed-form numpy DH FK (no Pinocchio): a cross-check."""
        a = self.arm(arm)
        t = mk.fk(a.params, q)
        tm = tcp_matrix(tcp)
        if tm is not None:
            t = t @ tm
        return t if frame == "base" else a.world_T_base @ t

    # --- Jacobians ----------------------------------------------------------------------------

    def _tcp_jac(self, a: ArmInfo, frame: Frame) -> tuple[Array, Array]:
        """After computeJointJacobians + updateFramePlacements: (TCP pose in world, 6x6 J)."""
        t = self.data.oMf[a.tcp_id].homogeneous
        j = pin.getFrameJacobian(self.model, self.data, a.tcp_id, _LWA)[:, a.pin_idx_q]
        return t, (self._rot6[a.index] @ j if frame == "base" else j)

    def jacobian(self, arm: str | int, q: Sequence[float] | Array, tcp: Tcp = None,
                 frame: Frame = "world") -> Array:
        """6x6 Jacobian (v; w) of one arm's TCP, axes of `frame`."""
        a = self.arm(arm)
        self._use_tcp(a, tcp)
        pin.computeJointJacobians(self.model, self.data, self._load_arm(a, q))
        pin.updateFramePlacements(self.model, self.data)
        return self._tcp_jac(a, frame)[1]

    def fk_jacobian_all(self, q_all: Sequence[float] | Array, tcps: Sequence[Tcp] | None = None,
                        frame: Frame = "world") -> list[tuple[Array, Array]]:
        """Fast path: (world TCP pose, 6x6 Jacobian) of every arm from one Pinocchio pass."""
        for a in self.arms:
            self._use_tcp(a, None if tcps is None else tcps[a.index])
        pin.computeJointJacobians(self.model, self.data, self._load(q_all))
        pin.updateFramePlacements(self.model, self.data)
        return [self._tcp_jac(a, frame) for a in self.arms]

    # --- relative pose ------------------------------------------------------------------------

    def relative_pose(self, q_all: Sequence[float] | Array, tcps: Sequence[Tcp] | None = None,
                      ref: str | int = 0, other: str | int = 1) -> Array:
        """Pose of `other`'s TCP in `ref`'s TCP frame (dual cell: right TCP in the left TCP frame)."""
        poses = self.fk_all(q_all, tcps)
        return inv_transform(poses[self.arm(ref).index]) @ poses[self.arm(other).index]

    # --- inverse kinematics -------------------------------------------------------------------

    def to_base_tool0(self, arm: str | int, pose: Array, tcp: Tcp = None, frame: Frame = "world") -> Array:
        """A TCP target in `frame` -> the tool0 pose in the arm's Base frame (what ik_all solves)."""
        a = self.arm(arm)
        t = a.base_T_world @ pose if frame == "world" else np.asarray(pose, dtype=float)
        tm = tcp_matrix(tcp)
        return t @ inv_transform(tm) if tm is not None else t

    def ik_all(self, arm: str | int, pose: Array, tcp: Tcp = None, frame: Frame = "world",
               q6_free: float = 0.0) -> list[Array]:
        """All analytic solutions (joints wrapped to (-pi, pi]); up to 8."""
        a = self.arm(arm)
        return mk.ik_all(a.params, self.to_base_tool0(a.name, pose, tcp, frame), q6_free)

    def ik(self, arm: str | int, pose: Array, q_ref: Sequence[float] | Array, tcp: Tcp = None,
           frame: Frame = "world", q_min: Array | None = None, q_max: Array | None = None) -> Array | None:
        """The solution nearest to q_ref (Euclidean, each joint's 2pi turn chosen freely) inside
        [q_min, q_max] (default: the controller's +-2pi). None if none fits.
        """
        a = self.arm(arm)
        qr = np.asarray(q_ref, dtype=float)
        sols = mk.ik_all(a.params, self.to_base_tool0(a.name, pose, tcp, frame), float(qr[5]))
        lo = np.asarray(a.params.q_min) if q_min is None else q_min
        hi = np.asarray(a.params.q_max) if q_max is None else q_max
        return nearest_solution(sols, qr, lo, hi)

    def branch(self, arm: str | int, q: Sequence[float] | Array) -> Branch:
        """IK branch labels of a configuration (see Branch)."""
        p = self.arm(arm).params
        t = mk.fk(p, q)
        t1 = float(q[0]) + p.dh_theta[0]
        d6 = p.dh_d[5]
        side = math.cos(t1) * (t[0, 3] - d6 * t[0, 2]) + math.sin(t1) * (t[1, 3] - d6 * t[1, 2])  # wrist centre
        return Branch(_sign(side), _sign(math.sin(float(q[2]) + p.dh_theta[2])),
                      _sign(math.sin(float(q[4]) + p.dh_theta[4])))


def _sign(x: float, eps: float = 1e-9) -> int:
    return 0 if abs(x) < eps else (1 if x > 0 else -1)


def nearest_solution(sols: Sequence[Array], q_ref: Array, q_min: Array, q_max: Array) -> Array | None:
    """Of the IK solutions, the one nearest to q_ref, each joint shifted by the 2pi turn nearest to
    q_ref that lies inside [q_min, q_max]; None if no solution fits the limits."""
    if not sols:
        return None
    s = np.asarray(sols)
    base = s + _TWO_PI * np.round((q_ref - s) / _TWO_PI)  # each joint's turn nearest to q_ref
    if np.all((base >= q_min) & (base <= q_max)):  # usual case: all inside, nothing else is nearer
        d = base - q_ref
        return base[int(np.argmin(np.einsum("ij,ij->i", d, d)))].copy()
    cand = base[None] + _SHIFTS[:, None, None]  # (3, k, 6): the neighbouring turns too
    ok = (cand >= q_min - 1e-12) & (cand <= q_max + 1e-12)
    dist = np.where(ok, np.abs(cand - q_ref), np.inf)
    pick = np.argmin(dist, axis=0)
    best = np.take_along_axis(dist, pick[None], axis=0)[0]
    cost = np.sum(best * best, axis=1)
    i = int(np.argmin(cost))
    if not np.isfinite(cost[i]):
        return None
    return np.take_along_axis(cand, pick[None], axis=0)[0][i].copy()

