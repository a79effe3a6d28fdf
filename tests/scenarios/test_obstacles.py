"""Issue #7 scenarios on the emulator process: a box pushed into the carry's path (a local
detour), a wall lowered into it and taken away (stop along the path, wait, re-plan from rest),
the depth sensor on, the controller's obstacle pipeline in the loop. Each passes its oracles on
both models and replays bit for bit on the lockstep clock: the same physics traces, the same
command log, the same detours spliced and stops begun at the same trajectory times."""

from __future__ import annotations

import numpy as np
import pytest
from urhil.scenarios.library import get
from urhil.scenarios.runner import evaluate, execute, obstacle_figures

pytestmark = pytest.mark.integration


def _record(name: str, seed: int = 0) -> dict:
    rec = execute(get(name), seed)
    verdicts = evaluate(rec)
    print(f"\n{name}: " + "; ".join(f"{'ok' if v['ok'] else 'FAIL'} {v['name']}: {v['figure']}" for v in verdicts))
    print(f"{name}: {obstacle_figures(rec)}")
    failed = [f"{v['name']}: {v['figure']}" for v in verdicts if not v["ok"]]
    assert not failed, failed
    detours = [(p.kind, p.t_splice, p.detour.height, p.detour.ramp, p.conflict) for r in rec.runs for p in r.detours]
    detours += [("stop", r.t_blocked, r.blocked.conflict) for r in rec.runs if r.blocked is not None]
    taken = [x[:4] for r in rec.runs for x in r.taken]  # without the wall time
    return {"traces": {a: np.array([[t, *q] for t, q in rec.traces[a]]) for a in ("left", "right")},
            "commands": np.array([[c.arm, c.t_traj, *c.q] for c in rec.commands]),
            "detours": detours, "taken": taken, "pushes": rec.pushes}


@pytest.mark.parametrize("name", ["obstacle_box_push", "obstacle_box_push_cb3", "obstacle_wall", "obstacle_wall_cb3"])
def test_obstacle_scenario_passes_and_replays_bit_for_bit(name: str) -> None:
    a, b = _record(name), _record(name)
    assert a["detours"], "no detour, no stop"
    assert a["pushes"] == b["pushes"]
    assert a["detours"] == b["detours"] and a["taken"] == b["taken"]
    assert a["commands"].shape == b["commands"].shape and np.array_equal(a["commands"], b["commands"])
    for arm in ("left", "right"):
        assert len(a["traces"][arm]) > 500 and a["traces"][arm].shape == b["traces"][arm].shape, arm
        assert np.array_equal(a["traces"][arm], b["traces"][arm]), f"{arm}: physics differs"
