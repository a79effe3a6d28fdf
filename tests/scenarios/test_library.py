"""Every scenario of the library on a fresh emulated cell: all its oracles pass. Also the
library's shape and the oracles' ability to fail on a record that breaks them."""

from __future__ import annotations

import pytest
from urhil.scenarios.base import Scenario, Verdict
from urhil.scenarios.library import all_scenarios, get
from urhil.scenarios.runner import format_report, run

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


@pytest.mark.integration
@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_scenario(scenario: Scenario) -> None:
    rep = run(scenario, seed=1, attempts=1)  # lockstep: a void run is a finding, not repeated
    print("\n" + format_report(rep))
    failed = [f"{v['name']}: {v['figure']}" for v in rep["oracles"] if not v["ok"]]
    if scenario.known_failure:  # a controller gap the scenario shows: it must still show it
        assert failed, f"known failure no longer seen ({scenario.known_failure}): mark the scenario fixed"
        pytest.xfail(scenario.known_failure + ": " + "; ".join(failed))
    assert not failed, "\n".join(failed)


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
