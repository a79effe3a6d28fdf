"""Movable scene objects: kinematic motions in cell time, the physics (mocap bodies, rebuilds),
the cell and its control endpoint, the collision path, and what the depth sensor sees of them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from urhil.emulator import config
from urhil.emulator.cell import Cell
from urhil.emulator.control_api import ControlServer
from urhil.emulator.control_client import ControlClient, ControlError
from urhil.emulator.physics import objects as om
from urhil.emulator.physics.world import CellPhysics
from urhil.models.cell import dual_cell
from urhil.models.mjcf import SceneObject
from urhil.models.params import HOME_Q

IDENTITY = (1.0, 0.0, 0.0, 0.0)


# -- motions (pure) ----------------------------------------------------------------------------
def test_twist_moves_linearly_and_turns_about_world_axes():
    m = om.parse_move({"velocity": [0.1, 0, -0.2], "angular": [0, 0, math.pi], "duration": 0.5},
                      (1.0, 2.0, 3.0), IDENTITY, t0=10.0)
    assert m.pose(9.0)[0] == (1.0, 2.0, 3.0)  # before the start: where it was
    p, q = m.pose(10.25)
    assert p == pytest.approx((1.025, 2.0, 2.95)) and q == pytest.approx((math.cos(math.pi / 8), 0, 0, math.sin(math.pi / 8)))
    assert m.pose(11.0)[0] == pytest.approx((1.05, 2.0, 2.9)) and m.done(10.5) and not m.done(10.4)


def test_waypoints_interpolate_hold_and_loop():
    req = {"waypoints": [{"t": 1.0, "pos": [1, 0, 0]}, {"t": 3.0, "pos": [1, 2, 0], "rpy": [0, 0, math.pi / 2]}]}
    m = om.parse_move(req, (0.0, 0.0, 0.0), IDENTITY, t0=5.0)
    assert m.pose(5.5)[0] == pytest.approx((0.5, 0, 0))  # from where it was to the first waypoint
    assert m.pose(7.0)[0] == pytest.approx((1, 1, 0))
    assert m.pose(7.0)[1] == pytest.approx((math.cos(math.pi / 8), 0, 0, math.sin(math.pi / 8)), abs=0.02)
    assert m.pose(100.0)[0] == pytest.approx((1, 2, 0)) and m.done(8.0)
    loop = om.parse_move({**req, "loop": True}, (0.0, 0.0, 0.0), IDENTITY, t0=5.0)
    assert loop.pose(5.0 + 3.0 + 0.5)[0] == pytest.approx((0.5, 0, 0)) and not loop.done(1e6)


@pytest.mark.parametrize("req,msg", [
    ({}, "exactly one"), ({"pos": [0, 0]}, "3 numbers"), ({"pos": [0, 0, 0], "velocity": [0, 0, 0]}, "exactly one"),
    ({"velocity": [0, 0, 0], "loop": True}, "unknown keys"), ({"velocity": [0, 0, 0], "duration": -1}, "duration"),
    ({"waypoints": []}, "waypoints"), ({"waypoints": [{"t": 1, "pos": [0, 0, 0]}, {"t": 1, "pos": [1, 0, 0]}]}, "increasing"),
    ({"pos": [0, float("nan"), 0]}, "finite"),
])
def test_bad_moves_get_clear_errors(req, msg):
    with pytest.raises(ValueError, match=msg):
        om.parse_move(req, (0.0, 0.0, 0.0), IDENTITY, 0.0)


# -- physics -------------------------------------------------------------------------------------
def test_a_kinematic_object_moves_without_a_rebuild_and_keeps_its_pose_across_one():
    cp = CellPhysics(dual_cell("ur10"), objects=[SceneObject("crate", "box", (0.1, 0.1, 0.1), (0, 0.7, 0.1), kinematic=True)])
    model = cp.model
    cp.set_object_pose("crate", (0.3, 0.6, 0.2), IDENTITY)
    assert cp.model is model and np.allclose(cp.object_pose("crate")[0], (0.3, 0.6, 0.2))
    cp.step(5)
    assert np.allclose(cp.object_pose("crate")[0], (0.3, 0.6, 0.2))  # physics does not move it
    cp.add_object(SceneObject("pin", "cylinder", (0.01, 0.05), (0.3, 0.8, 0.05)))
    assert cp.model is not model and np.allclose(cp.object_pose("crate")[0], (0.3, 0.6, 0.2))
    cp.remove_object("crate")
    assert [o.name for o in cp.objects] == ["pin"]
    with pytest.raises(KeyError, match="crate"):
        cp.object_pose("crate")
    with pytest.raises(ValueError, match="static"):
        cp.set_object_pose("pin", (0, 0, 0), IDENTITY)
    with pytest.raises(ValueError, match="exists"):
        cp.add_object(SceneObject("pin", "box", (0.1,) * 3, (0, 0, 0)))
    with pytest.raises(ValueError, match="no mass"):
        SceneObject("x", "box", (0.1,) * 3, (0, 0, 0), mass=1.0, kinematic=True)


def test_a_free_object_is_teleported_at_rest():
    cp = CellPhysics(dual_cell("ur10"), objects=[SceneObject("ball", "sphere", (0.04,), (0.0, 0.8, 0.5), mass=0.2)])
    cp.step(100)  # falling
    cp.set_object_pose("ball", (0.2, 0.8, 0.6), IDENTITY)
    assert np.allclose(cp.object_pose("ball")[0], (0.2, 0.8, 0.6))
    j = cp.model.joint("ball_free")
    assert np.all(cp.data.qvel[int(j.dofadr[0]) : int(j.dofadr[0]) + 6] == 0)


# -- the cell ------------------------------------------------------------------------------------
def _cell(objects=(), sensors=()) -> Cell:
    cfg = config.build(model="ur10", clock="virtual", boot="running", control_port=None)
    config.add_objects(cfg, list(objects))
    config.add_sensors(cfg, [dict(s) for s in sensors])
    return Cell(cfg)


def test_a_conveyor_in_the_cell_file_moves_on_the_cycle_grid():
    c = _cell(objects=[{"name": "crate", "shape": "box", "size": [0.05] * 3, "pos": [-0.6, 0.7, 0.05],
                        "kinematic": True, "move": {"velocity": [0.25, 0, 0], "duration": 2.0}}])
    c.run_cycles(125)  # 1 s on CB3's 8 ms grid; the pose of cycle k is set at its start
    (info,) = c.list_objects()
    assert info["kind"] == "kinematic" and info["moving"] == "twist"
    assert info["pos"][0] == pytest.approx(-0.6 + 0.25 * 124 * 0.008, abs=1e-12)
    c.run_cycles(200)
    (info,) = c.list_objects()
    assert info["pos"][0] == pytest.approx(-0.1, abs=1e-12) and info["moving"] is None


@pytest.mark.parametrize("bad,msg", [
    ({"name": "a", "shape": "cone", "size": [1], "pos": [0, 0, 0]}, "unknown shape"),
    ({"name": "a", "shape": "box", "size": [1, 1], "pos": [0, 0, 0]}, "3 positive"),
    ({"name": "a", "shape": "box", "size": [0.1] * 3, "pos": [0, 0, 0], "move": {"velocity": [1, 0, 0]}}, "kinematic"),
    ({"name": "a b", "shape": "box", "size": [0.1] * 3, "pos": [0, 0, 0]}, "letters"),
    ({"name": "a", "shape": "box", "size": [0.1] * 3, "pos": [0, 0, 0], "colour": 1}, "unknown object keys"),
    ({"name": "a", "shape": "box", "size": [0.1] * 3, "pos": [0, 0, 0], "kinematic": "false"}, "true or false"),
    ({"name": "table", "shape": "box", "size": [0.1] * 3, "pos": [0, 0, 0]}, "clashes"),
    ({"name": "right_x", "shape": "box", "size": [0.1] * 3, "pos": [0, 0, 0]}, "clashes"),
])
def test_bad_cell_file_objects(bad, msg):
    cfg = config.build(control_port=None)
    with pytest.raises(config.ConfigError, match=msg):
        config.add_objects(cfg, [bad])


def test_two_runs_with_a_moving_box_and_noise_give_the_same_clouds(cloud_cell):
    objects = [{"name": "crate", "shape": "box", "size": [0.08] * 3, "pos": [-0.5, 0.7, 0.3], "kinematic": True,
                "move": {"waypoints": [{"t": 0.5, "pos": [0.4, 0.6, 0.4]}], "loop": True}}]

    def run() -> list[np.ndarray]:
        cell, reader = cloud_cell("ur10e", sensors=[{"rate": 25, "noise": 0.003, "seed": 3, "width": 64,
                                                     "height": 48}], objects=objects)
        cell.arms["left"].move_joints([0.4, -1.3, 1.4, -1.7, -1.4, 0.3], v=1.0, a=2.0)
        reader.step(400)
        return [c.points for c in reader.clouds]

    a, b = run(), run()
    assert len(a) == 20 and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_a_kinematic_object_pushed_into_an_arm_protective_stops_it():
    c = _cell()
    p = c.physics.site_pose_world("left_tool0")[:3, 3]
    c.add_object(SceneObject("ram", "box", (0.05,) * 3, (p[0], p[1] + 0.4, p[2]), kinematic=True),
                 {"velocity": [0, -0.5, 0], "duration": 1.0})
    left, right = c.arms["left"].status, c.arms["right"].status
    for _ in range(125):
        c.cycle()
        if left.is_protective_stopped:
            break
    assert left.is_protective_stopped and not right.is_protective_stopped
    assert any("ram" in (k.body1, k.body2) and k.arm1 in ("left", None) for k in c.physics.contacts())


# -- the control endpoint --------------------------------------------------------------------------
@pytest.fixture
def api():
    """A cell that is not running: each request runs at once, between the cycles the test runs."""
    c = _cell(sensors=[{"rate": 125, "shutter": "global", "see_arms": False}])
    srv = ControlServer(c, "127.0.0.1", 0)
    srv.start()
    yield c, ControlClient(srv.url)
    srv.stop()


def _near(points: np.ndarray, centre, half: float) -> int:
    return int(np.sum(np.all(np.abs(points - np.asarray(centre)) <= half + 1e-3, axis=1)))


def test_objects_over_the_control_endpoint_move_the_points(api):
    c, ctl = api
    a, b = (-0.3, 0.6, 0.3), (0.3, 0.6, 0.5)
    info = ctl.add_object("crate", "box", [0.06] * 3, a, kinematic=True)
    assert info["kind"] == "kinematic" and info["pos"] == pytest.approx(a)
    c.cycle()
    pts = c.sensors["depth"].last.points
    assert _near(pts, a, 0.06) > 20 and _near(pts, b, 0.06) == 0
    ctl.move_object("crate", pos=list(b))
    c.cycle()
    pts = c.sensors["depth"].last.points
    assert _near(pts, a, 0.06) == 0 and _near(pts, b, 0.06) > 20
    ctl.move_object("crate", velocity=[0.0, 0.0, -0.5], duration=0.4)  # 0.2 m down over 50 cycles
    c.run_cycles(60)
    assert ctl.objects()[0]["pos"] == pytest.approx((0.3, 0.6, 0.3), abs=1e-9)
    pts = c.sensors["depth"].last.points
    assert _near(pts, (0.3, 0.6, 0.3), 0.06) > 20 and _near(pts, b, 0.06) < 5
    (s,) = ctl.sensors()
    assert s["name"] == "depth" and s["clouds"] == 62 and s["every_cycles"] == 1
    ctl.remove_object("crate")
    c.cycle()
    assert ctl.objects() == [] and _near(c.sensors["depth"].last.points, (0.3, 0.6, 0.3), 0.06) == 0


def test_control_endpoint_errors(api):
    _, ctl = api
    with pytest.raises(ControlError, match="404 no object 'ghost'"):
        ctl.move_object("ghost", pos=[0, 0, 0])
    with pytest.raises(ControlError, match="404 no object"):
        ctl.remove_object("ghost")
    with pytest.raises(ControlError, match="400 unknown shape"):
        ctl.add_object("x", "cone", [0.1], [0, 0, 0])
    ctl.add_object("fixture", "box", [0.1] * 3, [0, 0.8, 0.1])
    with pytest.raises(ControlError, match="409"):
        ctl.add_object("fixture", "box", [0.1] * 3, [0, 0.8, 0.1])
    with pytest.raises(ControlError, match="400 .*static"):
        ctl.move_object("fixture", velocity=[1, 0, 0])
    with pytest.raises(ControlError, match="400 a move takes exactly one"):
        ctl.move_object("fixture")
    with pytest.raises(ControlError, match="400 .*clashes"):
        ctl.add_object("left_box", "box", [0.1] * 3, [0, 0.8, 0.1])
    assert [o["kind"] for o in ctl.objects()] == ["static"]  # the world is as it was


def test_the_arms_at_home_are_seen_unless_hidden():
    """HOME_Q is where the cell's arms boot: the default sensor sees them (the cloud has no labels)."""
    both = _cell(sensors=[{"rate": 125, "shutter": "global"}])
    hidden = _cell(sensors=[{"rate": 125, "shutter": "global", "see_arms": False}])
    for c in (both, hidden):
        assert np.allclose(c.physics.q("left"), HOME_Q)
        c.cycle()
    assert len(both.sensors["depth"].last.points) > len(hidden.sensors["depth"].last.points) + 100
