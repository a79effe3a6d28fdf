"""Cell layout: which arms stand where.

Each arm's base_link is mounted at (base_xyz, base_rpy) in the world (z up, the base plate's
top face at z = 0). The UR controller's 'Base' frame is base_link rotated pi about z, so with
identity mounts each controller's X/Y point along world -X/-Y.
"""

from __future__ import annotations

from dataclasses import dataclass

from urhil.models.params import get_params

Vec3 = tuple[float, float, float]

DUAL_SPACING = 1.0  # m between neighbouring base_links


@dataclass(frozen=True)
class ArmMount:
    name: str  # "left" / "right" / ...; also the body, joint and site prefix
    model: str  # "ur10" / "ur10e"
    base_xyz: Vec3 = (0.0, 0.0, 0.0)
    base_rpy: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"arm name must be an identifier, got {self.name!r}")
        get_params(self.model)  # validates the model name

    @property
    def prefix(self) -> str:
        return f"{self.name}_"


@dataclass(frozen=True)
class CellDescription:
    arms: tuple[ArmMount, ...]
    table: bool = True

    def __post_init__(self) -> None:
        names = [a.name for a in self.arms]
        if not names:
            raise ValueError("a cell needs at least one arm")
        if len(set(names)) != len(names):
            raise ValueError(f"arm names must be unique: {names}")
        # "left_" must not be a prefix of another arm's name (e.g. "left" and "left_b").
        for a in names:
            for b in names:
                if a != b and b.startswith(a + "_"):
                    raise ValueError(f"arm name {a!r} is a prefix of {b!r}")

    def arm(self, name: str) -> ArmMount:
        for a in self.arms:
            if a.name == name:
                return a
        raise KeyError(name)

    @property
    def arm_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.arms)


def row_positions(n: int, spacing: float = DUAL_SPACING) -> tuple[Vec3, ...]:
    """Where n arms in a row stand: along world x, ``spacing`` apart, centred on x = 0 (two arms:
    x = -0.5 m and +0.5 m)."""
    x0 = -spacing * (n - 1) / 2
    return tuple((x0 + i * spacing, 0.0, 0.0) for i in range(n))


DUAL_BASES: dict[str, Vec3] = dict(zip(("left", "right"), row_positions(2), strict=True))


def dual_cell(model: str = "ur10", table: bool = True) -> CellDescription:
    """The standard dual-arm cell: left at x = -0.5 m, right at x = +0.5 m."""
    return CellDescription(tuple(ArmMount(name, model, xyz) for name, xyz in DUAL_BASES.items()), table=table)


def linear_cell(model: str, n: int, spacing: float = DUAL_SPACING, table: bool = True) -> CellDescription:
    """n arms in a row along world x, `spacing` apart and centred on x = 0.

    n = 2 gives the dual cell (left/right); otherwise the arms are arm1..armN from -x to +x.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    names = ("left", "right") if n == 2 else tuple(f"arm{i + 1}" for i in range(n))
    return CellDescription(
        tuple(ArmMount(nm, model, xyz) for nm, xyz in zip(names, row_positions(n, spacing), strict=True)),
        table=table,
    )
