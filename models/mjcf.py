"""MJCF text for a whole cell (MuJoCo): arms, base plate, table and scene objects.

Per arm (prefix "<name>_"): bodies <p>base_link .. <p>wrist_3_link with the URDF joint
origins and inertials of models.params (inertia tensors rotated into the link frame, since
`fullinertia` cannot be combined with a quat), rough collision capsules, and the sites
<p>base (UR 'Base' = base_link rotated pi about z), <p>tool0, <p>flange, <p>ft_frame.

Servo (per joint): PD with a velocity reference plus gravity compensation,
    tau = clamp(kp (q_ref - q) + kv (qd_ref - qd) + g(q), +-effort)
made of a <position kp> and a <velocity kv> actuator (ctrl = q_ref, qd_ref), body gravcomp
routed through the actuators (actuatorgravcomp) and the joint actuatorfrcrange clamp.
Actuator order per arm: 6 position actuators, then 6 velocity actuators.

MuJoCo does not filter parent-child contacts when the parent is welded to the world, so the
base and plate contacts with the shoulder/upper arm are excluded explicitly.

Geom groups (they filter ray casts, not contacts): the arms' geoms are in ARM_GEOM_GROUP, the
plate, table and scene objects in ENV_GEOM_GROUP, so a depth sensor can leave the arms out as a
self-filtering real setup would.

Scene objects are static (children of body `scene`), free (a freejoint, when they have a mass)
or kinematic (a top-level mocap body: the emulator sets its pose every cycle without a rebuild,
and it still collides with the arms, which it pushes but which cannot push it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from urhil.models.cell import CellDescription
from urhil.models.kinematics import rpy_to_matrix
from urhil.models.params import (
    BASE_FRAME_ORIGIN,
    BASE_LINK_INERTIA_ORIGIN,
    FLANGE_ORIGIN,
    FT_FRAME_ORIGIN,
    TOOL0_ORIGIN,
    RobotParams,
    get_params,
)

DEFAULT_TIMESTEP = 0.002
DEFAULT_KP: tuple[float, ...] = (20000.0,) * 6  # N m / rad
# N m s / rad. Bounded by kv < 2 I_min / dt (I_min: the joint's own inertia incl. armature:
# pan 0.64, lift 2.2, elbow 2.0, wrists 0.10 kg m^2): when the effort clamp is active MuJoCo
# drops the damping derivative, the explicit step dt*effort/I then overshoots the linear band
# 2*effort/kv and a clamped joint limit-cycles at 250 Hz (seen with kv = 1000 on the wrists).
DEFAULT_KV: tuple[float, ...] = (500.0, 1000.0, 800.0, 80.0, 80.0, 80.0)
ARMATURE = 0.1  # not UR data (menagerie value); stands in for the reflected rotor inertia
DAMPING = (10.0, 10.0, 5.0, 2.0, 2.0, 2.0)

PLATE_BODY = "dual_base"
TABLE_BODY = "table"
SCENE_BODY = "scene"
PLATE_THICKNESS = 0.04
PLATE_MARGIN = 0.3  # plate extends this far beyond the outermost bases
# Table: in front of the arms (world +y), top level with the plate, clear of the home poses.
TABLE_Y = (0.45, 1.25)
TABLE_THICKNESS = 0.05
TABLE_X_MARGIN = 0.6
ENV_GEOM_GROUP = 0
ARM_GEOM_GROUP = 1


@dataclass(frozen=True)
class SceneObject:
    """A simple object: static (attached to body `scene`) if mass is None, else free; kinematic
    (a mocap body, moved by the emulator) if ``kinematic``, which takes no mass.

    size follows MuJoCo: box half-extents (3), sphere (radius,), cylinder (radius, half-length).
    """

    name: str
    shape: str  # "box" | "sphere" | "cylinder"
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass: float | None = None
    rgba: tuple[float, float, float, float] = (0.8, 0.5, 0.2, 1.0)
    friction: float = 1.0
    kinematic: bool = False

    def __post_init__(self) -> None:
        n = {"box": 3, "sphere": 1, "cylinder": 2}.get(self.shape)
        if n is None:
            raise ValueError(f"unknown shape {self.shape!r}")
        if len(self.size) != n or any(s <= 0 for s in self.size):
            raise ValueError(f"{self.shape} needs {n} positive size values, got {self.size}")
        if self.mass is not None and self.mass <= 0:
            raise ValueError("mass must be positive (or None for a static object)")
        if self.kinematic and self.mass is not None:
            raise ValueError("a kinematic object has no mass: the emulator moves it")
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"object name must be letters, digits, '_' or '-', got {self.name!r}")


def _f(x: float) -> str:
    return repr(float(x))


def _v(v: Iterable[float]) -> str:
    return " ".join(_f(x) for x in v)


def rpy_to_quat(rpy: Sequence[float]) -> tuple[float, float, float, float]:
    """(w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll)."""
    hr, hp, hy = rpy[0] / 2, rpy[1] / 2, rpy[2] / 2
    cr, sr, cp, sp, cy, sy = math.cos(hr), math.sin(hr), math.cos(hp), math.sin(hp), math.cos(hy), math.sin(hy)
    return (
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    )


def _quat_mul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _full_inertia(rpy: Sequence[float], i6: Sequence[float]) -> tuple[float, ...]:
    """URDF (ixx ixy ixz iyy iyz izz) in a frame rotated by rpy -> MJCF fullinertia in the link
    frame (Ixx Iyy Izz Ixy Ixz Iyz)."""
    ixx, ixy, ixz, iyy, iyz, izz = i6
    i = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    r = rpy_to_matrix(rpy[0], rpy[1], rpy[2])
    j = r @ i @ r.T
    return (j[0, 0], j[1, 1], j[2, 2], j[0, 1], j[0, 2], j[1, 2])


def _capsules(p: RobotParams) -> tuple[tuple[tuple[float, ...], float], ...]:
    """Rough collision capsules (fromto, radius) per moving link, in the link frames."""
    a2, a3, d4, d5, d6 = p.dh_a[1], p.dh_a[2], p.dh_d[3], p.dh_d[4], p.dh_d[5]
    # The real tubes sit off the DH plane along the joint axes (shoulder/elbow offsets of
    # ur_description's meshes); d4 is where the wrist-1 housing ends.
    z_ua = d4 + 0.01  # upper-arm tube offset along the shoulder-lift axis
    z_fa = 0.05  # forearm tube offset along the elbow axis
    return (
        # shoulder: pan housing around the vertical axis
        ((0.0, 0.0, -0.04, 0.0, 0.0, 0.04), 0.075),
        # upper arm: lift housing along its axis, tube, elbow housing
        ((0.0, 0.0, 0.04, 0.0, 0.0, z_ua), 0.075),
        ((a2 * 0.1, 0.0, z_ua, a2 * 0.9, 0.0, z_ua), 0.06),
        ((a2, 0.0, z_ua, a2, 0.0, 0.07), 0.06),
        # forearm tube from the elbow axis to the wrist-1 axis
        ((0.0, 0.0, z_fa, a3, 0.0, z_fa), 0.05),
        # wrist 1 housing along its axis (back to the forearm tube)
        ((0.0, 0.0, z_fa - d4, 0.0, 0.0, 0.0), 0.05),
        # wrist 2 housing along its axis
        ((0.0, 0.0, -d5 + 0.055, 0.0, 0.0, 0.0), 0.05),
        # wrist 3 housing, behind the flange face (tool0 z = 0)
        ((0.0, 0.0, -d6 + 0.04, 0.0, 0.0, -0.045), 0.045),
    )


_CAPSULE_LINK = (0, 1, 1, 1, 2, 3, 4, 5)  # index into link_names for each capsule above


def collision_capsules(p: RobotParams) -> tuple[tuple[str, tuple[float, ...], float], ...]:
    """The physics' collision capsules as (link name, fromto in the link frame, radius): the one
    source the controller's obstacle geometry reads too."""
    return tuple((p.link_names[_CAPSULE_LINK[k]], fromto, r) for k, (fromto, r) in enumerate(_capsules(p)))


def _arm_xml(params: RobotParams, p: str, xyz: Sequence[float], rpy: Sequence[float],
             out: list[str], contact: list[str]) -> None:
    out.append(f'<body name="{p}base_link" pos="{_v(xyz)}" quat="{_v(rpy_to_quat(rpy))}">')
    out.append(f'<site name="{p}base" quat="{_v(rpy_to_quat(BASE_FRAME_ORIGIN.rpy))}" size="0.01"/>')
    out.append(f'<body name="{p}base_link_inertia" quat="{_v(rpy_to_quat(BASE_LINK_INERTIA_ORIGIN.rpy))}">')
    bi = params.base_inertia
    out.append(f'<inertial pos="0 0 0" mass="{_f(params.base_mass)}" diaginertia="{_v((bi[0], bi[3], bi[5]))}"/>')
    h = 0.4 * params.dh_d[0]
    out.append(f'<geom name="{p}base_geom" type="cylinder" size="0.09 {_f(h)}" pos="0 0 {_f(h)}" '
               f'group="{ARM_GEOM_GROUP}" rgba="0.3 0.3 0.35 1"/>')
    caps = _capsules(params)
    for j in range(6):
        link, inert, o = params.link_names[j], params.links[j], params.joint_origins[j]
        out.append(f'<body name="{p}{link}" pos="{_v(o.xyz)}" quat="{_v(rpy_to_quat(o.rpy))}" gravcomp="1">')
        out.append(
            f'<inertial pos="{_v(inert.com)}" mass="{_f(inert.mass)}" '
            f'fullinertia="{_v(_full_inertia(inert.rpy, inert.inertia))}"/>'
        )
        e = params.effort[j]
        out.append(
            f'<joint name="{p}{params.joint_names[j]}" axis="0 0 1" range="{_f(params.q_min[j])} {_f(params.q_max[j])}" '
            f'actuatorfrcrange="{_f(-e)} {_f(e)}" actuatorgravcomp="true" armature="{_f(ARMATURE)}" '
            f'damping="{_f(DAMPING[j])}"/>'
        )
        for k, (fromto, radius) in enumerate(caps):
            if _CAPSULE_LINK[k] == j:
                out.append(
                    f'<geom name="{p}{link}_c{k}" type="capsule" fromto="{_v(fromto)}" size="{_f(radius)}" '
                    f'group="{ARM_GEOM_GROUP}" rgba="0.6 0.65 0.7 1"/>'
                )
    # wrist_3_link is open: its frame sites.
    q_flange = rpy_to_quat(FLANGE_ORIGIN.rpy)
    q_tool0 = _quat_mul(q_flange, rpy_to_quat(TOOL0_ORIGIN.rpy))  # ~identity; composed, not assumed
    out.append(f'<site name="{p}flange" quat="{_v(q_flange)}" size="0.01"/>')
    out.append(f'<site name="{p}tool0" quat="{_v(q_tool0)}" size="0.01"/>')
    out.append(f'<site name="{p}ft_frame" quat="{_v(rpy_to_quat(FT_FRAME_ORIGIN.rpy))}" size="0.01"/>')
    out.append("</body>" * 6 + "</body></body>")
    contact += [
        f'<exclude body1="{p}base_link_inertia" body2="{p}shoulder_link"/>',
        f'<exclude body1="{p}base_link_inertia" body2="{p}upper_arm_link"/>',
        f'<exclude body1="{PLATE_BODY}" body2="{p}shoulder_link"/>',
    ]


def _object_xml(o: SceneObject) -> str:
    geom = (
        f'<geom name="{o.name}" type="{o.shape}" size="{_v(o.size)}" rgba="{_v(o.rgba)}" '
        f'friction="{_f(o.friction)} 0.005 0.0001"'
        + (f' mass="{_f(o.mass)}"' if o.mass is not None else "")
        + "/>"
    )
    joint = f'<freejoint name="{o.name}_free"/>' if o.mass is not None else ""
    mocap = ' mocap="true"' if o.kinematic else ""
    return f'<body name="{o.name}"{mocap} pos="{_v(o.pos)}" quat="{_v(rpy_to_quat(o.rpy))}">{joint}{geom}</body>'


def _gains(g: float | Sequence[float]) -> tuple[float, ...]:
    t = (float(g),) * 6 if isinstance(g, int | float) else tuple(float(x) for x in g)
    if len(t) != 6:
        raise ValueError("gains: a scalar or 6 values")
    return t


def cell_mjcf(
    cell: CellDescription,
    timestep: float = DEFAULT_TIMESTEP,
    objects: Sequence[SceneObject] = (),
    kp: float | Sequence[float] = DEFAULT_KP,
    kv: float | Sequence[float] = DEFAULT_KV,
) -> str:
    """The MJCF of the cell. Static objects go into body `scene`; free and kinematic ones are
    top level."""
    names = {a.name for a in cell.arms} | {PLATE_BODY, TABLE_BODY, SCENE_BODY}
    for o in objects:
        if o.name in names or any(o.name.startswith(a.prefix) for a in cell.arms):
            raise ValueError(f"object name {o.name!r} clashes with the cell's names")
        names.add(o.name)
    kps, kvs = _gains(kp), _gains(kv)
    xs = [a.base_xyz[0] for a in cell.arms]
    x_lo, x_hi = min(xs) - PLATE_MARGIN, max(xs) + PLATE_MARGIN
    out = [
        '<mujoco model="urhil_cell">',
        '<compiler angle="radian" autolimits="true"/>',
        f'<option timestep="{_f(timestep)}" gravity="0 0 -9.81" integrator="implicitfast"/>',
        "<worldbody>",
        '<light pos="0 0 3" dir="0 0 -1"/>',
        f'<body name="{PLATE_BODY}" pos="{_f((x_lo + x_hi) / 2)} 0 {_f(-PLATE_THICKNESS / 2)}">'
        f'<geom name="{PLATE_BODY}_geom" type="box" size="{_f((x_hi - x_lo) / 2)} {_f(PLATE_MARGIN)} '
        f'{_f(PLATE_THICKNESS / 2)}" rgba="0.25 0.25 0.25 1"/></body>',
    ]
    if cell.table:
        tx_lo, tx_hi = min(xs) - TABLE_X_MARGIN, max(xs) + TABLE_X_MARGIN
        out.append(
            f'<body name="{TABLE_BODY}" pos="{_f((tx_lo + tx_hi) / 2)} {_f(sum(TABLE_Y) / 2)} {_f(-TABLE_THICKNESS / 2)}">'
            f'<geom name="{TABLE_BODY}_geom" type="box" size="{_f((tx_hi - tx_lo) / 2)} '
            f'{_f((TABLE_Y[1] - TABLE_Y[0]) / 2)} {_f(TABLE_THICKNESS / 2)}" rgba="0.6 0.5 0.4 1"/></body>'
        )
    contact: list[str] = []
    actuators: list[str] = []
    for arm in cell.arms:
        params = get_params(arm.model)
        _arm_xml(params, arm.prefix, arm.base_xyz, arm.base_rpy, out, contact)
        for j, jn in enumerate(params.joint_names):
            actuators.append(f'<position name="{arm.prefix}{jn}_pos" joint="{arm.prefix}{jn}" kp="{_f(kps[j])}"/>')
        for j, jn in enumerate(params.joint_names):
            actuators.append(f'<velocity name="{arm.prefix}{jn}_vel" joint="{arm.prefix}{jn}" kv="{_f(kvs[j])}"/>')
    static = [o for o in objects if o.mass is None and not o.kinematic]
    out.append(f'<body name="{SCENE_BODY}">' + "".join(_object_xml(o) for o in static) + "</body>")
    out += [_object_xml(o) for o in objects if o.mass is not None or o.kinematic]
    out.append("</worldbody>")
    out.append("<contact>" + "".join(contact) + "</contact>")
    out.append("<actuator>" + "".join(actuators) + "</actuator>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"
