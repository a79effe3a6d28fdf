"""What the 3D view draws, read from the compiled MuJoCo model (no rerun here).

Every body that carries geoms becomes one entity; its shapes are expressed once in the body
frame, and only the poses of bodies that can move (not welded to the world) are sampled per
frame. The model is the one physics steps, so what is drawn is what collides.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray
from urhil.models.mjcf import PLATE_BODY, SCENE_BODY, TABLE_BODY

_SHAPES = {
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsules",
    int(mujoco.mjtGeom.mjGEOM_BOX): "boxes",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinders",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "spheres",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "spheres",
}


@dataclass
class Shapes:
    """Shapes of one kind on one body, in the body frame. quat is (x, y, z, w) as rerun wants."""

    kind: str  # capsules | boxes | cylinders | spheres
    pos: list[NDArray[np.float64]] = field(default_factory=list)  # capsules: the start cap centre
    quat: list[NDArray[np.float64]] = field(default_factory=list)
    size: list[NDArray[np.float64]] = field(default_factory=list)  # see SceneBody.add
    rgba: list[tuple[int, int, int, int]] = field(default_factory=list)


@dataclass
class SceneBody:
    body_id: int
    entity: str  # e.g. world/left/shoulder_link
    dynamic: bool
    pos: NDArray[np.float64]  # world pose at build time (used for the static ones)
    quat_xyzw: NDArray[np.float64]
    shapes: dict[str, Shapes] = field(default_factory=dict)


def _xyzw(wxyz: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]])


def entity_of(body: str, arm_prefixes: dict[str, str]) -> str:
    """world/<arm>/<link> for arm bodies, world/table, world/base (plate), world/scene/<name>."""
    for arm, prefix in arm_prefixes.items():
        if body.startswith(prefix):
            return f"world/{arm}/{body[len(prefix):]}"
    if body == TABLE_BODY:
        return "world/table"
    if body == PLATE_BODY:
        return "world/base"
    if body == SCENE_BODY:
        return "world/scene"
    return f"world/scene/{body}"


def scene_bodies(model: mujoco.MjModel, data: mujoco.MjData, arm_prefixes: dict[str, str]) -> list[SceneBody]:
    """The drawable bodies of the model, with data's current poses (forward already run)."""
    out: dict[int, SceneBody] = {}
    for g in range(model.ngeom):
        kind = _SHAPES.get(int(model.geom_type[g]))
        b = int(model.geom_bodyid[g])
        if kind is None or b == 0:
            continue
        sb = out.get(b)
        if sb is None:
            sb = out[b] = SceneBody(b, entity_of(model.body(b).name, arm_prefixes),
                                    dynamic=int(model.body_weldid[b]) != 0,
                                    pos=data.xpos[b].copy(), quat_xyzw=_xyzw(data.xquat[b]))
        sh = sb.shapes.setdefault(kind, Shapes(kind))
        pos, q, size = model.geom_pos[g].copy(), model.geom_quat[g], model.geom_size[g]
        if kind == "capsules":  # rerun's capsule runs from its origin along +z
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, q)
            pos -= rot.reshape(3, 3)[:, 2] * size[1]
            sh.size.append(np.array([size[0], 2 * size[1]]))  # radius, length
        elif kind == "boxes":
            sh.size.append(size[:3].copy())  # half sizes
        elif kind == "cylinders":
            sh.size.append(np.array([size[0], 2 * size[1]]))  # radius, length
        elif int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_SPHERE):
            sh.size.append(np.full(3, size[0]))  # ellipsoid half sizes
        else:
            sh.size.append(size[:3].copy())
        sh.pos.append(pos)
        sh.quat.append(_xyzw(q))
        sh.rgba.append(tuple(int(round(255 * c)) for c in model.geom_rgba[g]))  # type: ignore[arg-type]
    return [out[b] for b in sorted(out)]
