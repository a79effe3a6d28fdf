"""Controller tasks of the scenarios and figures on the emulator's physics trace.

``standard_carry`` (urhil.controller.tasks): both TCPs 0.4 m apart in front of the bases, tool z
axes facing, the left goes +y with the right at a fixed relative pose. ``relative_errors``: the physics' relative pose
against the planned one, both arms at the same controller time. ``collision_goal``: a joint
goal that drives the right arm into the left.
"""

from __future__ import annotations

import math

import numpy as np
from urhil.controller.kinematics import CellKinematics, inv_transform, matrix_to_rotvec
from urhil.controller.tasks import CarryTask, pose, standard_carry

REST_SPEED = 2e-3  # rad/s, every joint: at rest


def paired_trace(emu, t_from: float, t_to: float = math.inf) -> list[tuple[float, list[float], list[float]]]:
    """(left controller time, q left, q right) of the physics at every cell cycle whose left time
    is in [t_from, t_to]. Paired by the cell's cycle, not by controller time: an arm's clock may
    be offset, drift, or restart with its controller (its time then goes back, and the window
    is taken in the newest boot that reaches it: a run a restart ended never completed).
    ``emu``: anything with ``control.trace``."""
    boots: list[list[tuple]] = [[]]
    for e in emu.control.trace("left", t_from, cycles=True):
        if boots[-1] and e[0] <= boots[-1][-1][0]:
            boots.append([])
        boots[-1].append(e)
    left: list[tuple] = next((b for b in reversed(boots) if b and b[0][0] <= t_to), [])
    left = [e for e in left if e[0] <= t_to]
    if not left:
        return []
    right = {k: q for _, q, k in emu.control.trace("right", cycles=True, cycle_from=left[0][2])}
    return [(t, q, right[k]) for t, q, k in left if k in right]


def relative_errors(emu, kin: CellKinematics, rel: np.ndarray, t_from: float, t_to: float):
    """(left times, position error m, rotation error rad) of the physics' relative pose, both
    arms at the same cell cycle, over [t_from, t_to] of the left arm's controller time."""
    pairs = paired_trace(emu, t_from, t_to)
    ts = [t for t, _, _ in pairs]
    dp, dr = [], []
    for _, ql, qr in pairs:
        m = kin.relative_pose(np.concatenate([ql, qr]))
        e = inv_transform(rel) @ m
        dp.append(float(np.linalg.norm(e[:3, 3])))
        dr.append(float(np.linalg.norm(matrix_to_rotvec(e[:3, :3]))))
    return np.array(ts), np.array(dp), np.array(dr)


def collision_goal(kin: CellKinematics, q_start: np.ndarray, overlap: float = 0.08) -> np.ndarray:
    """12 joints with the right flange driven ``overlap`` m through the left one (the standard
    carry's flanges face each other along x): a joint move there makes the wrists collide."""
    t_l, t_r = kin.fk_all(q_start, (None, None))
    want = t_r.copy()
    want[0, 3] = t_l[0, 3] - overlap
    qr = kin.ik("right", want, q_start[6:])
    if qr is None:
        raise ValueError("right arm cannot reach the collision pose")
    return np.concatenate([q_start[:6], qr])


__all__ = ["CarryTask", "standard_carry", "paired_trace", "relative_errors", "pose", "collision_goal", "REST_SPEED"]


def carry_errors(emu, kin: CellKinematics, result, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose errors (m, rad) over the carry runs of ``result`` that ran to the end."""
    dps, drs = [], []
    for r in result.runs:
        if r.completed and r.label == "carry":
            _, dp, dr = relative_errors(emu, kin, rel, r.t_ctrl_start, r.t_ctrl_start + r.t_end)
            dps.append(dp)
            drs.append(dr)
    return np.concatenate(dps), np.concatenate(drs)
