"""Every scenario of the library on a fresh emulated cell: all its oracles pass, and a few of
them (a fault and its recovery, a local detour, a stop along the path and its re-plan) replay bit
for bit on the lockstep clock: run twice with the same seed, the same physics traces (both arms),
command log, faults, detours, stops and pushes. Also the library's shape and the oracles' ability
to fail on a record that breaks them."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from urhil.scenarios.base import RunRecord, Scenario, Verdict
from urhil.scenarios.library import all_scenarios, get
from urhil.scenarios.runner import evaluate, execute, format_report, obstacle_figures, run

SCENARIOS = all_scenarios()
FAMILIES = {"protective_stop", "robot_estop", "latency", "drop", "stall", "disconnect", "controller_restart",
            "clock_drift", "speed_slider", "runtime_exception"}


def test_library_covers_every_fault_family() -> None:
    assert len(SCENARIOS) >= 12
    kinds = {f["kind"] for s in SCENARIOS for f in s.faults}
    assert FAMILIES <= kinds
    assert any(s.task == "collide" for s in SCENARIOS)
    assert {f["arm"] for s in SCENARIOS for f in s.faults if f["kind"] == "protective_stop"} == {"left", "right"}
    for s in SCENARIOS:
        assert s.oracles and s.description


def test_unknown_scenario_names_the_library() -> None:
    with pytest.raises(KeyError, match="protective_stop_left"):
        get("no_such_scenario")


# Run a second time and compared: a protective stop followed to rest and recovered, a command
# stall and its recovery, a local detour spliced in, a stop along the path and a re-plan from rest.
REPLAYED = ("protective_stop_left", "command_stall_left", "obstacle_box_push_cb3", "obstacle_wall_cb3")


def digest(rec: RunRecord) -> dict[str, Any]:
    """What must be identical between two runs with the same seed."""
    return {"traces": {a: np.array([[t, *q] for t, q in rec.traces[a]]) for a in ("left", "right")},
            "commands": np.array([[c.arm, c.t_traj, *c.q] for c in rec.commands]),
            "faults": [(f.arm, f.kind, f.news_tctrl) for f in rec.faults],
            "detours": [(p.kind, p.t_splice, p.detour.height, p.detour.ramp, p.conflict)
                        for r in rec.runs for p in r.detours]
                       + [("stop", r.t_blocked, r.blocked.conflict) for r in rec.runs if r.blocked is not None],
            "taken": [x[:4] for r in rec.runs for x in r.taken],  # without the wall time
            "pushes": rec.pushes}


def assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    for key in ("faults", "detours", "taken", "pushes"):
        assert a[key] == b[key], key
    assert a["commands"].shape == b["commands"].shape and np.array_equal(a["commands"], b["commands"]), "commands"
    for arm in ("left", "right"):
        ta, tb = a["traces"][arm], b["traces"][arm]
        assert len(ta) > 500 and ta.shape == tb.shape and np.array_equal(ta, tb), f"{arm}: physics differs"


@pytest.mark.integration
@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_scenario(scenario: Scenario) -> None:
    rec = execute(scenario, seed=1)  # lockstep: one run, a void run is a finding
    verdicts = evaluate(rec)
    print(f"\n{scenario.name}: " + "; ".join(f"{'ok' if v['ok'] else 'FAIL'} {v['name']}: {v['figure']}"
                                            for v in verdicts))
    if scenario.obstacles is not None:
        print(f"{scenario.name}: {obstacle_figures(rec)}")
    failed = [f"{v['name']}: {v['figure']}" for v in verdicts if not v["ok"]]
    if scenario.known_failure:  # a controller gap the scenario shows: it must still show it
        assert failed, f"known failure no longer seen ({scenario.known_failure}): mark the scenario fixed"
        pytest.xfail(scenario.known_failure + ": " + "; ".join(failed))
    assert not failed, "\n".join(failed)
    if scenario.name in REPLAYED:
        first = digest(rec)
        assert first["faults"] or first["detours"], "nothing happened to replay"
        assert_same(first, digest(execute(scenario, seed=1)))


def test_a_failing_oracle_fails_the_report(monkeypatch: pytest.MonkeyPatch) -> None:
    """The runner turns an oracle's failure (or its exception) into a failed report."""
    from urhil.scenarios import runner
    from urhil.scenarios.base import Oracle

    def boom(rec) -> Verdict:
        raise RuntimeError("no trace")

    sc = Scenario("probe", "probe", (), (Oracle("passes", lambda r: Verdict(True, "1")),
                                         Oracle("fails", lambda r: Verdict(False, "2")), Oracle("raises", boom)))

    class Rec:
        scenario = sc
        error = None
        faults: list = []
        result = None
        injected_at = 0.0

    monkeypatch.setattr(runner, "execute", lambda *a, **k: Rec())
    rep = run(sc)
    assert not rep["passed"]
    assert [v["ok"] for v in rep["oracles"]] == [True, False, False]
    assert "RuntimeError" in rep["oracles"][2]["figure"]
    assert "FAIL" in format_report(rep)


def test_cli_lists_the_library_and_exits_nonzero_on_a_failed_oracle(capsys, monkeypatch) -> None:
    from urhil.scenarios import runner

    from urhil.cli import main

    assert main(["scenario", "list"]) == 0
    out = capsys.readouterr().out
    assert all(s.name in out for s in SCENARIOS)
    assert main(["scenario", "run", "no_such_scenario"]) == 2
    seen = {}

    def fake_run(sc, seed=0, record=None, viz=False, clock=None):
        seen.update(name=sc.name, seed=seed, record=record)
        return {"scenario": sc.name, "seed": seed, "passed": seed == 0, "wall_s": 0.1, "error": None,
                "faults": [], "recoveries": 0, "oracles": [{"name": "o", "ok": seed == 0, "figure": "f"}]}

    monkeypatch.setattr(runner, "run", fake_run)
    assert main(["scenario", "run", "protective_stop_left", "--seed", "0"]) == 0
    assert main(["scenario", "run", "protective_stop_left", "--seed", "7", "--record", "/tmp/x.rrd"]) == 1
    assert seen == {"name": "protective_stop_left", "seed": 7, "record": "/tmp/x.rrd"}
    assert "FAIL" in capsys.readouterr().out


@pytest.mark.integration
def test_holding_instead_of_following_breaks_the_grasp(monkeypatch: pytest.MonkeyPatch) -> None:
    """The protective stop scenarios' through-the-stop oracle fails when the healthy arm is simply
    held (it brakes on its own profile, the stopped arm on the safety system's): the follow is
    what keeps the grasp, and the regrasp comes back without it."""
    from urhil.controller.dual import DualArmController

    monkeypatch.setattr(DualArmController, "follow_stops", False)
    rep = run(get("protective_stop_left"), seed=1, attempts=1)
    kept = next(v for v in rep["oracles"] if v["name"].startswith("relative pose kept through the stop"))
    print(kept["figure"])
    assert not kept["ok"]
    assert [v["ok"] for v in rep["oracles"] if v is not kept] == [True] * (len(rep["oracles"]) - 1)
