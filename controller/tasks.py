"""The controller's standard tasks on a dual-arm cell (what ``urhil control`` and the demo run,
and what the scenarios carry).

``standard_carry``: both TCPs 0.4 m apart in front of the bases, tool z axes facing; the left TCP
goes ``length`` m along +y with the right one at a fixed relative pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from urhil.controller.kinematics import CellKinematics, inv_transform
from urhil.models.kinematics import rpy_to_matrix

# IK seeds of the carry's start: elbows up, the right elbow above the table.
SEED_LEFT = (2.34, -1.44, -2.0, -2.84, -2.37, -1.57)
SEED_RIGHT = (-2.324, -1.692, 2.086, -0.393, 2.388, 1.571)


def pose(xyz: tuple[float, float, float], rot: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = xyz
    return t


@dataclass
class CarryTask:
    q_start: np.ndarray  # 12 joints at the carry's start
    rel: np.ndarray  # right TCP in the left TCP frame
    goal: np.ndarray  # left TCP goal (world)


def standard_carry(kin: CellKinematics, length: float = 0.3) -> CarryTask:
    t_l = pose((-0.2, -0.45, 0.45), rpy_to_matrix(0.0, math.pi / 2, 0.0))
    t_r = pose((0.2, -0.45, 0.45), rpy_to_matrix(0.0, -math.pi / 2, 0.0))
    left, right = (a.name for a in kin.arms)
    ql = kin.ik(left, t_l, np.array(SEED_LEFT))
    qr = kin.ik(right, t_r, np.array(SEED_RIGHT))
    if ql is None or qr is None:
        raise RuntimeError("the standard carry is out of reach of this cell")
    goal = t_l.copy()
    goal[1, 3] += length
    return CarryTask(np.concatenate([ql, qr]), inv_transform(t_l) @ t_r, goal)
