"""A seed that matters: random RTDE drops replay identically with the same seed and differ with
another (the library's scenarios replay bit for bit through their faults: test_library)."""

from __future__ import annotations

import numpy as np
import pytest
from urhil.scenarios.base import Scenario
from urhil.scenarios.runner import evaluate, execute

pytestmark = pytest.mark.integration

# Random RTDE drops (p = 0.5 for 0.3 s) on the left arm: the seed decides which states are lost;
# the loop sends no command in a cycle without both arms' new states and catches up in the next
# (too few drops in a row for the programs' 100 ms read timeout: the carry goes on).
SEEDED_DROP = Scenario(
    "seeded_drop_left", "random RTDE drops on the left arm (seeded)",
    ({"kind": "drop", "arm": "left", "channel": "rtde", "direction": "from_arm", "p": 0.5, "duration": 0.3},), ())


def _replay(sc: Scenario, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray, list]:
    rec = execute(sc, seed)
    failed = [f"{v['name']}: {v['figure']}" for v in evaluate(rec) if not v["ok"]]
    assert not failed, failed
    assert rec.error is None and rec.completed, rec.error
    traces = {a: np.array([[t, *q] for t, q in rec.traces[a]]) for a in ("left", "right")}
    cmds = np.array([[c.arm, c.t_traj, *c.q] for c in rec.commands])
    return traces, cmds, [(f.arm, f.kind, f.news_tctrl) for f in rec.faults]


def _same(a, b) -> None:
    (ta, ca, fa), (tb, cb, fb) = a, b
    assert fa == fb
    assert ca.shape == cb.shape and np.array_equal(ca, cb), "command logs differ"
    for arm in ta:
        assert len(ta[arm]) > 1000 and ta[arm].shape == tb[arm].shape, arm
        assert np.array_equal(ta[arm], tb[arm]), f"{arm}: physics differs"


def test_the_seed_decides_random_drops() -> None:
    a, b, c = _replay(SEEDED_DROP, 1), _replay(SEEDED_DROP, 1), _replay(SEEDED_DROP, 2)
    _same(a, b)
    assert a[1].shape != c[1].shape or not np.array_equal(a[1], c[1]), "another seed, the same commands"
