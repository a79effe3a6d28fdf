"""Parameter tables, kinematics hash, cell descriptions."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.models.cell import ArmMount, CellDescription, dual_cell, linear_cell
from urhil.models.kinhash import hash_bytes, kinematics_hash, kinematics_text
from urhil.models.params import JOINT_NAMES, UR10, UR10E, get_params

# --- params ----------------------------------------------------------------------------------


def test_get_params_names() -> None:
    assert get_params("ur10") is UR10
    assert get_params("UR10e") is UR10E
    for bad in ("ur5", "", "ur10 ", "ur10ee"):
        with pytest.raises(ValueError, match="unknown robot model"):
            get_params(bad)


@pytest.mark.parametrize("p", [UR10, UR10E], ids=lambda p: p.name)
def test_identity_fields(p) -> None:
    assert p.robot_type == 2
    assert p.joint_names == JOINT_NAMES == (
        "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
        "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
    )
    assert {"ur10": "UR10", "ur10e": "UR10e"}[p.name] == p.display_name
    assert p.dh_theta == (0.0,) * 6
    assert p.dh_alpha == (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
    assert p.dh_alpha_reported == (1.570796327, 0.0, 0.0, 1.570796327, -1.570796327, 0.0)


@pytest.mark.parametrize("p", [UR10, UR10E], ids=lambda p: p.name)
def test_joint_origins_match_dh(p) -> None:
    o = p.joint_origins
    assert o[0].xyz == (0.0, 0.0, p.dh_d[0])
    assert o[2].xyz[0] == p.dh_a[1]
    assert o[3].xyz == (p.dh_a[2], 0.0, p.dh_d[3])
    assert o[4].xyz[1] == -p.dh_d[4] and abs(o[4].xyz[2]) < 1e-10
    assert o[5].xyz[1] == p.dh_d[5] and abs(o[5].xyz[2]) < 1e-10


def test_tables() -> None:
    assert UR10.dh_d == (0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922)
    assert UR10.dh_a == (0.0, -0.612, -0.5723, 0.0, 0.0, 0.0)
    assert UR10E.dh_d == (0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655)
    assert UR10E.dh_a == (0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0)
    assert UR10.effort == (330, 330, 150, 56, 56, 56)
    assert UR10E.effort == (330, 330, 150, 54, 54, 54)
    for p in (UR10, UR10E):
        assert p.qd_max == pytest.approx((2.0944, 2.0944, 3.1416, 3.1416, 3.1416, 3.1416), abs=1e-4)
        assert p.q_max == pytest.approx((2 * math.pi,) * 6) and p.q_min == pytest.approx((-2 * math.pi,) * 6)
        assert p.ros_q_max[2] == pytest.approx(math.pi)
    assert UR10.total_mass == pytest.approx(32.435)
    assert UR10E.total_mass == pytest.approx(33.104)
    assert UR10.links[1].com == (-0.232, 0.0, 0.158)
    assert UR10E.links[2].com == (-0.33155, 0.0, 0.068)


def test_params_are_frozen() -> None:
    with pytest.raises(AttributeError):
        UR10.name = "x"  # type: ignore[misc]


# --- kinematics hash -------------------------------------------------------------------------


@pytest.mark.parametrize("p, expected", [(UR10, "calib_17227329492635474227"), (UR10E, "calib_5119701370761913513")],
                         ids=["ur10", "ur10e"])
def test_kinematics_hash_of_models(p, expected: str) -> None:
    assert kinematics_hash(p.dh_theta, p.dh_d, p.dh_a, p.dh_alpha) == expected == p.kinematics_hash
    # URSim's rounded alpha prints the same at precision 6.
    assert kinematics_hash(p.dh_theta, p.dh_d, p.dh_a, p.dh_alpha_reported) == expected


def test_kinematics_hash_other_ur_models() -> None:
    # UR5 / UR5e nominal DH: independent vectors (S1 default_kinematics.yaml hashes).
    z = [0.0] * 6
    al = [math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0]
    assert kinematics_hash(z, [0.089159, 0, 0, 0.10915, 0.09465, 0.0823], [0, -0.425, -0.39225, 0, 0, 0], al) \
        == "calib_209549117540498681"
    assert kinematics_hash(z, [0.1625, 0, 0, 0.1333, 0.0997, 0.0996], [0, -0.425, -0.3922, 0, 0, 0], al) \
        == "calib_12788084448423163542"


def test_kinematics_text_and_sensitivity() -> None:
    p = UR10
    assert kinematics_text(p.dh_theta, p.dh_d, p.dh_a, p.dh_alpha).startswith("00.127301.5708")
    assert kinematics_text([-0.0] * 6, [0] * 6, [0] * 6, [0] * 6) == "-0000" * 6
    d = list(p.dh_d)
    d[0] += 1e-4  # a calibrated robot prints different digits -> different hash
    assert kinematics_hash(p.dh_theta, d, p.dh_a, p.dh_alpha) != p.kinematics_hash
    d[0] = p.dh_d[0] + 1e-9  # below the printed precision -> same hash
    assert kinematics_hash(p.dh_theta, d, p.dh_a, p.dh_alpha) == p.kinematics_hash


_CXX = r"""
#include <functional>
#include <iostream>
#include <string>
int main() { std::string line; while (std::getline(std::cin, line)) std::cout << std::hash<std::string>{}(line) << "\n"; }
"""


@pytest.fixture(scope="module")
def cxx_hasher(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("g++") is None:
        pytest.skip("no g++: cannot build the libstdc++ std::hash oracle")
    d = tmp_path_factory.mktemp("cxx")
    (d / "h.cpp").write_text(_CXX)
    subprocess.run(["g++", "-O1", "-o", str(d / "h"), str(d / "h.cpp")], check=True, timeout=120)
    return d / "h"


@settings(max_examples=30, deadline=None)
@given(st.lists(st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), max_size=40),
                min_size=1, max_size=20))
def test_hash_bytes_matches_libstdcxx(cxx_hasher: Path, lines: list[str]) -> None:
    out = subprocess.run([str(cxx_hasher)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                         check=True, timeout=30).stdout.split()
    assert [int(x) for x in out] == [hash_bytes(s.encode()) for s in lines]


def test_hash_bytes_of_model_text_matches_libstdcxx(cxx_hasher: Path) -> None:
    texts = [kinematics_text(p.dh_theta, p.dh_d, p.dh_a, p.dh_alpha) for p in (UR10, UR10E)]
    out = subprocess.run([str(cxx_hasher)], input="\n".join(texts) + "\n", capture_output=True, text=True,
                         check=True, timeout=30).stdout.split()
    assert [f"calib_{x}" for x in out] == [UR10.kinematics_hash, UR10E.kinematics_hash]


# --- cell ------------------------------------------------------------------------------------


def test_dual_cell() -> None:
    c = dual_cell()
    assert c.arm_names == ("left", "right")
    assert c.arm("left").base_xyz == (-0.5, 0.0, 0.0) and c.arm("right").base_xyz == (0.5, 0.0, 0.0)
    assert c.arm("left").prefix == "left_" and c.arm("left").model == "ur10"
    assert c.table
    assert dual_cell("ur10e").arm("right").model == "ur10e"
    with pytest.raises(KeyError):
        c.arm("middle")


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_linear_cell(n: int) -> None:
    c = linear_cell("ur10e", n)
    xs = [a.base_xyz[0] for a in c.arms]
    assert len(xs) == n and sum(xs) == pytest.approx(0.0)
    assert all(b - a == pytest.approx(1.0) for a, b in zip(xs, xs[1:], strict=False))
    assert len(set(c.arm_names)) == n
    if n == 2:
        assert c == dual_cell("ur10e")


def test_cell_validation() -> None:
    with pytest.raises(ValueError):
        ArmMount("left", "ur3")
    with pytest.raises(ValueError):
        ArmMount("le ft", "ur10")
    with pytest.raises(ValueError):
        CellDescription((ArmMount("a", "ur10"), ArmMount("a", "ur10", (1.0, 0.0, 0.0))))
    with pytest.raises(ValueError):
        CellDescription((ArmMount("a", "ur10"), ArmMount("a_b", "ur10", (1.0, 0.0, 0.0))))
    with pytest.raises(ValueError):
        CellDescription(())
    with pytest.raises(ValueError):
        linear_cell("ur10", 0)
