"""Robot parameters for the UR10 (CB3) and UR10e: the one source of truth.

Physics (MJCF), Pinocchio (URDF), the numpy kinematics and the protocol fields
(KINEMATICS_INFO DH tables, joint limits in configuration data) all read these.

Facts transcribed from:
- UniversalRobots/Universal_Robots_ROS2_Description, config/ur10{,e}/*.yaml and
  urdf/ur_macro.xacro (tag 2.4.5), BSD-3-Clause, Copyright (c) Universal Robots A/S /
  ROS-Industrial: default_kinematics.yaml (joint origins, hash), joint_limits.yaml,
  physical_parameters.yaml (masses, CoMs, inertias).
- Universal Robots article "DH Parameters for calculations of kinematics and dynamics"
  (nominal DH tables, masses and CoMs).
- UR's "Client Interface" guide ("Remote Control Via TCP/IP"), configuration data sub-package:
  the joint acceleration limit and the motion defaults the controller reports (values as a URSim
  5.8 capture shows them).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

PI = math.pi
HALF_PI = math.pi / 2

Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
# The usual UR "home" pose: upper arm up, forearm forward, tool pointing down.
HOME_Q: tuple[float, ...] = (0.0, -HALF_PI, HALF_PI, -HALF_PI, -HALF_PI, 0.0)

# The controller's motion defaults (configuration data; also PolyScope's defaults of a move):
# joint moves at 60 deg/s and 80 deg/s^2, tool moves at 250 mm/s and 1.2 m/s^2, blend radius 0.25 m.
JOINT_SPEED_DEFAULT = math.radians(60.0)  # rad/s
JOINT_ACCELERATION_DEFAULT = math.radians(80.0)  # rad/s^2
TOOL_SPEED_DEFAULT = 0.25  # m/s
TOOL_ACCELERATION_DEFAULT = 1.2  # m/s^2
EQ_RADIUS_DEFAULT = 0.25  # m

# Child link of each joint above, in the ur_macro.xacro naming.
LINK_NAMES: tuple[str, ...] = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)


@dataclass(frozen=True)
class Origin:
    """URDF-style origin: translation, then rpy with R = Rz(yaw) Ry(pitch) Rx(roll)."""

    xyz: Vec3
    rpy: Vec3


@dataclass(frozen=True)
class Inertial:
    """Link mass properties in the URDF link frame.

    `inertia` = (ixx, ixy, ixz, iyy, iyz, izz) about the CoM, expressed in the frame
    rotated by `rpy` (the URDF <inertial><origin rpy>).
    """

    mass: float
    com: Vec3
    rpy: Vec3
    inertia: Vec6


# Fixed frames of ur_macro.xacro, identical for both models (parent, child, origin).
BASE_LINK_INERTIA_ORIGIN = Origin((0.0, 0.0, 0.0), (0.0, 0.0, PI))  # base_link -> base_link_inertia
BASE_FRAME_ORIGIN = Origin((0.0, 0.0, 0.0), (0.0, 0.0, PI))  # base_link -> base (UR 'Base')
FT_FRAME_ORIGIN = Origin((0.0, 0.0, 0.0), (PI, 0.0, 0.0))  # wrist_3_link -> ft_frame
FLANGE_ORIGIN = Origin((0.0, 0.0, 0.0), (0.0, -HALF_PI, -HALF_PI))  # wrist_3_link -> flange
TOOL0_ORIGIN = Origin((0.0, 0.0, 0.0), (HALF_PI, 0.0, HALF_PI))  # flange -> tool0


@dataclass(frozen=True)
class RobotParams:
    name: str  # "ur10" / "ur10e"
    display_name: str  # "UR10" / "UR10e"
    robot_type: int  # primary-interface robot type (2 = UR10, both series)
    e_series: bool  # its controller: e-Series (software 5.x) or CB3 (3.x)
    kinematics_hash: str  # calib_... that ur_robot_driver computes from the DH below
    joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    # Nominal DH (standard convention), as reported in KINEMATICS_INFO.
    dh_theta: Vec6
    dh_a: Vec6
    dh_d: Vec6
    dh_alpha: Vec6
    # URDF joint origins of the six revolute joints (parent link -> child link).
    joint_origins: tuple[Origin, ...]
    # Limits. Controller position range is +-2pi on every joint; ROS limits the elbow to +-pi.
    q_min: Vec6
    q_max: Vec6
    ros_q_min: Vec6
    ros_q_max: Vec6
    qd_max: Vec6  # rad/s
    qdd_max: Vec6  # rad/s^2, the hard limit the configuration data reports (UR publishes no other)
    effort: Vec6  # N m
    links: tuple[Inertial, ...]  # shoulder .. wrist_3
    # Base (base_link_inertia) modelled as a solid cylinder about its z axis.
    base_mass: float
    base_radius: float
    base_length: float

    @property
    def dh_alpha_reported(self) -> Vec6:
        """alpha as URSim sends it in KINEMATICS_INFO: rounded to 9 decimals (1.570796327)."""
        return _v6(round(x, 9) for x in self.dh_alpha)

    @property
    def base_inertia(self) -> Vec6:
        """Cylinder inertia (ixx, ixy, ixz, iyy, iyz, izz) of the base about its CoM."""
        m, r, h = self.base_mass, self.base_radius, self.base_length
        ixx = m * (3.0 * r * r + h * h) / 12.0
        return (ixx, 0.0, 0.0, ixx, 0.0, 0.5 * m * r * r)

    @property
    def total_mass(self) -> float:
        return self.base_mass + sum(link.mass for link in self.links)


def _v6(values: Iterable[float]) -> Vec6:
    a, b, c, d, e, f = values
    return (a, b, c, d, e, f)


_ALPHA: Vec6 = (HALF_PI, 0.0, 0.0, HALF_PI, -HALF_PI, 0.0)
_TWO_PI6: Vec6 = _v6([2 * PI] * 6)
_ROS_Q_MAX: Vec6 = (2 * PI, 2 * PI, PI, 2 * PI, 2 * PI, 2 * PI)
_QD_MAX: Vec6 = _v6(math.radians(v) for v in (120, 120, 180, 180, 180, 180))  # 120 / 180 deg/s
_QDD_MAX: Vec6 = _v6([40.0] * 6)  # rad/s^2 on every joint (URSim 5.8's configuration data)

# Rotations of the inertia frames and the tensors: the same for both models in the source
# (the UR10e tensors are byte-identical to the UR10 ones there, probably copied).
_INERTIA_RPY: tuple[Vec3, ...] = (
    (HALF_PI, 0.0, 0.0),
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 0.0),
    (HALF_PI, 0.0, 0.0),
    (-HALF_PI, 0.0, 0.0),
    (0.0, 0.0, 0.0),
)
_INERTIA: tuple[Vec6, ...] = (
    (0.03408, 0.00002, -0.00425, 0.03529, 0.00008, 0.02156),
    (0.02814, 0.00005, -0.01561, 0.77068, 0.00002, 0.76943),
    (0.01014, 0.00008, 0.00916, 0.30928, 0.0, 0.30646),
    (0.00296, -0.00001, 0.0, 0.00222, -0.00024, 0.00258),
    (0.00296, -0.00001, 0.0, 0.00222, -0.00024, 0.00258),
    (0.00040, 0.0, 0.0, 0.00041, 0.0, 0.00034),
)


def _links(masses: Vec6, coms: tuple[Vec3, ...]) -> tuple[Inertial, ...]:
    return tuple(Inertial(m, c, r, i) for m, c, r, i in zip(masses, coms, _INERTIA_RPY, _INERTIA, strict=True))


def _joint_origins(d1: float, a2: float, a3: float, d4: float, d5: float, d6: float,
                   z5: float, z6: float) -> tuple[Origin, ...]:
    # Calibration-free defaults of default_kinematics.yaml; the ~1e-11 z offsets and the
    # 1.570796327 rolls are artefacts of ur_calibration run against URSim, kept for ROS parity.
    return (
        Origin((0.0, 0.0, d1), (0.0, 0.0, 0.0)),
        Origin((0.0, 0.0, 0.0), (1.570796327, 0.0, 0.0)),
        Origin((a2, 0.0, 0.0), (0.0, 0.0, 0.0)),
        Origin((a3, 0.0, d4), (0.0, 0.0, 0.0)),
        Origin((0.0, -d5, z5), (1.570796327, 0.0, 0.0)),
        Origin((0.0, d6, z6), (1.570796326589793, PI, PI)),
    )


UR10 = RobotParams(
    name="ur10",
    display_name="UR10",
    robot_type=2,
    e_series=False,
    kinematics_hash="calib_17227329492635474227",
    joint_names=JOINT_NAMES,
    link_names=LINK_NAMES,
    dh_theta=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    dh_a=(0.0, -0.612, -0.5723, 0.0, 0.0, 0.0),
    dh_d=(0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922),
    dh_alpha=_ALPHA,
    joint_origins=_joint_origins(0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922,
                                 -2.373046667922381e-11, -1.891053610911353e-11),
    q_min=_v6(-v for v in _TWO_PI6),
    q_max=_TWO_PI6,
    ros_q_min=_v6(-v for v in _ROS_Q_MAX),
    ros_q_max=_ROS_Q_MAX,
    qd_max=_QD_MAX,
    qdd_max=_QDD_MAX,
    effort=(330.0, 330.0, 150.0, 56.0, 56.0, 56.0),
    links=_links(
        (7.1, 12.7, 4.27, 2.0, 2.0, 0.365),
        ((0.021, -0.027, 0.0), (-0.232, 0.0, 0.158), (-0.3323, 0.0, 0.068),
         (0.0, -0.018, 0.007), (0.0, 0.018, -0.007), (0.0, 0.0, -0.026)),
    ),
    base_mass=4.0,  # "might be incorrect" in the source
    base_radius=0.075,
    base_length=0.038,
)

UR10E = RobotParams(
    name="ur10e",
    display_name="UR10e",
    robot_type=2,
    e_series=True,
    kinematics_hash="calib_5119701370761913513",
    joint_names=JOINT_NAMES,
    link_names=LINK_NAMES,
    dh_theta=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    dh_a=(0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0),
    dh_d=(0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655),
    dh_alpha=_ALPHA,
    joint_origins=_joint_origins(0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655,
                                 -2.458164590756244e-11, -2.390480459346185e-11),
    q_min=_v6(-v for v in _TWO_PI6),
    q_max=_TWO_PI6,
    ros_q_min=_v6(-v for v in _ROS_Q_MAX),
    ros_q_max=_ROS_Q_MAX,
    qd_max=_QD_MAX,
    qdd_max=_QDD_MAX,
    # Wrist 54 N m since the source's 2024-09 dynamics update (older sources: 56).
    effort=(330.0, 330.0, 150.0, 54.0, 54.0, 54.0),
    links=_links(
        (7.369, 13.051, 3.989, 2.1, 1.98, 0.615),
        ((0.021, -0.027, 0.0), (-0.2327, 0.0, 0.158), (-0.33155, 0.0, 0.068),
         (0.0, -0.018, 0.007), (0.0, 0.018, -0.007), (0.0, 0.0, -0.026)),
    ),
    base_mass=4.0,
    base_radius=0.075,
    base_length=0.038,
)

MODELS: dict[str, RobotParams] = {p.name: p for p in (UR10, UR10E)}


def get_params(name: str) -> RobotParams:
    """Parameters by model name ("ur10", "ur10e"; case-insensitive)."""
    try:
        return MODELS[name.lower()]
    except (KeyError, AttributeError):
        raise ValueError(f"unknown robot model {name!r}; known: {', '.join(sorted(MODELS))}") from None
