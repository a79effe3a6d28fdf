"""URDF text with the ur_macro.xacro structure, for Pinocchio (pin.buildModelFromXML).

Links: base_link, base_link_inertia, shoulder..wrist_3, ft_frame, base, flange, tool0.
No geometry (Pinocchio only needs kinematics and inertia here). Position limits are the ROS
ones (elbow +-pi); the controller's +-2pi live in RobotParams.q_min/q_max.
"""

from __future__ import annotations

from urhil.models.cell import CellDescription
from urhil.models.params import (
    BASE_FRAME_ORIGIN,
    BASE_LINK_INERTIA_ORIGIN,
    FLANGE_ORIGIN,
    FT_FRAME_ORIGIN,
    TOOL0_ORIGIN,
    Origin,
    RobotParams,
    get_params,
)


def _f(x: float) -> str:
    return repr(float(x))  # shortest round-tripping text: no precision lost


def _v(v: tuple[float, ...]) -> str:
    return " ".join(_f(x) for x in v)


def _origin(o: Origin) -> str:
    return f'<origin xyz="{_v(o.xyz)}" rpy="{_v(o.rpy)}"/>'


def _inertial(mass: float, com: tuple[float, float, float], rpy: tuple[float, float, float],
              i: tuple[float, ...]) -> str:
    return (
        f'<inertial><origin xyz="{_v(com)}" rpy="{_v(rpy)}"/><mass value="{_f(mass)}"/>'
        f'<inertia ixx="{_f(i[0])}" ixy="{_f(i[1])}" ixz="{_f(i[2])}" iyy="{_f(i[3])}" '
        f'iyz="{_f(i[4])}" izz="{_f(i[5])}"/></inertial>'
    )


def _fixed(name: str, parent: str, child: str, o: Origin) -> str:
    return f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>{_origin(o)}</joint>'


def _arm_body(params: RobotParams, p: str) -> list[str]:
    out = [
        f'<link name="{p}base_link"/>',
        f'<link name="{p}base_link_inertia">'
        + _inertial(params.base_mass, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), params.base_inertia)
        + "</link>",
        _fixed(f"{p}base_link-base_link_inertia", f"{p}base_link", f"{p}base_link_inertia",
               BASE_LINK_INERTIA_ORIGIN),
    ]
    parent = f"{p}base_link_inertia"
    for j in range(6):
        link, inert, o = params.link_names[j], params.links[j], params.joint_origins[j]
        out.append(f'<link name="{p}{link}">{_inertial(inert.mass, inert.com, inert.rpy, inert.inertia)}</link>')
        out.append(
            f'<joint name="{p}{params.joint_names[j]}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{p}{link}"/>{_origin(o)}<axis xyz="0 0 1"/>'
            f'<limit lower="{_f(params.ros_q_min[j])}" upper="{_f(params.ros_q_max[j])}" '
            f'effort="{_f(params.effort[j])}" velocity="{_f(params.qd_max[j])}"/>'
            '<dynamics damping="0" friction="0"/></joint>'
        )
        parent = f"{p}{link}"
    out += [
        f'<link name="{p}ft_frame"/>',
        _fixed(f"{p}wrist_3_link-ft_frame", f"{p}wrist_3_link", f"{p}ft_frame", FT_FRAME_ORIGIN),
        f'<link name="{p}base"/>',
        _fixed(f"{p}base_link-base_fixed_joint", f"{p}base_link", f"{p}base", BASE_FRAME_ORIGIN),
        f'<link name="{p}flange"/>',
        _fixed(f"{p}wrist_3-flange", f"{p}wrist_3_link", f"{p}flange", FLANGE_ORIGIN),
        f'<link name="{p}tool0"/>',
        _fixed(f"{p}flange-tool0", f"{p}flange", f"{p}tool0", TOOL0_ORIGIN),
    ]
    return out


def arm_urdf(params: RobotParams, prefix: str = "") -> str:
    """One arm, root link {prefix}base_link."""
    body = "\n  ".join(_arm_body(params, prefix))
    return f'<?xml version="1.0"?>\n<robot name="{prefix}{params.name}">\n  {body}\n</robot>\n'


def cell_urdf(cell: CellDescription) -> str:
    """All arms of the cell under a root link `world` (joint {prefix}base_joint at each mount)."""
    lines = ['<link name="world"/>']
    for arm in cell.arms:
        lines += _arm_body(get_params(arm.model), arm.prefix)
        lines.append(_fixed(f"{arm.prefix}base_joint", "world", f"{arm.prefix}base_link",
                            Origin(arm.base_xyz, arm.base_rpy)))
    body = "\n  ".join(lines)
    return f'<?xml version="1.0"?>\n<robot name="cell">\n  {body}\n</robot>\n'
