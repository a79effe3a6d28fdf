"""The obstacle pipeline on the real-time clock, with the monitor's worker thread: an emulator
process with the depth sensor and a box already standing under the carry's path; the controller
(cloud client and worker threads) sees it before it moves, plans the carry around it from rest
(the worker thread answers assess()) and never comes near it. No timing is asserted.

Known limit (see the report of issue #7): on this shared 2-core machine the worker's replanning
shares the interpreter with the loop and the RTDE receivers, and the carry may be stopped by a
timing fault (a stale state, a robot program's read timeout) and recovered; so the outcome
asserted is the safe one: completed, or stopped by one of those faults, never touched. One model:
the real-time path is the same on both; both models' obstacle scenarios run in lockstep
(tests/scenarios/test_obstacles.py), where they replay bit for bit."""

from __future__ import annotations

from urhil.scenarios import oracles as o
from urhil.scenarios import scene_oracles as so
from urhil.scenarios.base import Scenario
from urhil.scenarios.library import CLEARANCE, HELD_R
from urhil.scenarios.runner import format_report, run

BOX_IN_PATH = {"name": "box", "shape": "box", "size": [0.07, 0.07, 0.1], "pos": [0.0, -0.1, 0.2], "kinematic": True}


def test_a_box_in_the_path_from_the_start_is_gone_around() -> None:
    model = "ur10e"
    sc = Scenario(f"box_in_path_{model}", "a box under the path before the carry starts", (),
                  (so.detoured(("local", "global"), 1), o.no_collision(), so.min_clearance("box", CLEARANCE, HELD_R),
                   o.within_limits()),  # no command-gap oracle: on the wall clock a gap is the host's
                  model=model, clock="realtime", length=0.7, emulator_args=("--depth-sensor",),
                  objects=(BOX_IN_PATH,), obstacles={"held_radius": HELD_R}, stale_after=0.5)
    rep = run(sc)
    print("\n" + format_report(rep))
    failed = [f"{v['name']}: {v['figure']}" for v in rep["oracles"] if not v["ok"]]
    assert not failed, "\n".join(failed)
    timing = ("stale", "control_link", "program")
    assert rep["error"] is None or any(k in rep["error"] for k in ("recover", "not within")), rep["error"]
    assert all(f.split(":")[1].split(" ")[0] in timing for f in rep["faults"]), rep["faults"]
