"""Suite-wide test policy: how the suite is spread over pytest-xdist workers (``.ci/run`` runs
``-n 2 --dist loadgroup --no-loadscope-reorder``). No test is rerun: a behaviour test gives the
same verdict on an idle and on a loaded host (the lockstep clock), and the few real-time smoke
tests assert only what holds on a loaded 2-core machine."""

from __future__ import annotations

import pytest

# Tests that run a controller loop against an emulated cell on the real-time clock (the features
# that have no lockstep: the ur_rtde backend, forwarded execution, the obstacle monitor's worker
# thread, the demo, and one smoke test of the own backend's real-time path). They form one xdist
# group, so one worker runs them one after the other: two 500 Hz loops and their emulators at once
# would only make each other late. They assert completion, stops and recoveries, no timing.
REALTIME_MODULES = (
    "tests/integration/test_controller_realtime.py",
    "tests/integration/test_controller_urrtde.py",
    "tests/integration/test_controller_urrtde_faults.py",
    "tests/integration/test_demo.py",
    "tests/integration/test_ur_rtde_control.py",
    "tests/integration/test_controller_forward.py",
    "tests/integration/test_state_skew.py",
    "tests/integration/test_obstacles_realtime.py",
)

# Lockstep cells (the controller steps the emulator's clock): CPU-bound, and each test starts its
# own cell on leased addresses, so each test is a unit of work of its own, spread over both
# workers beside the real-time group. (test_controller_cli.py: ``control`` on a lockstep cell;
# ``status`` only samples a second of RTDE, no control loop.)
SPREAD_MODULES = (
    "tests/integration/test_controller_cli.py",
    "tests/scenarios/test_library.py",
    "tests/scenarios/test_replay.py",
    "tests/integration/test_controller.py",
    "tests/integration/test_controller_faults.py",
)

# xdist groups (used by --dist loadgroup; without xdist the marks do nothing):
# * the real-time modules form one group (above);
# * each test of SPREAD_MODULES is a group of its own;
# * every other module is a group of its own: a module-scoped emulator is started once, and
#   the modules that serve a fixed loopback address (127.0.0.9 in tests/protocols, ...) never
#   run twice at once.
REALTIME_GROUP = "realtime"


# tests/hil is the HIL suite a user runs against an emulated cell or real arms. In a run of the
# whole suite it would be a duplicate: tests/integration/test_hil_plugin.py runs it whole against
# an emulated cell under -n 2 (asserting all its tests passed) and against arms given by address.
# So it is deselected (reported as such) unless a path inside it is named on the command line.
HIL_SUITE = "tests/hil"


def _module(item: pytest.Item) -> str:
    return item.nodeid.split("::", 1)[0]


def _names_hil_suite(config: pytest.Config) -> bool:
    hil = (config.rootpath / HIL_SUITE).resolve()
    for arg in config.args:
        path = (config.invocation_params.dir / arg.split("::", 1)[0]).resolve()
        if path == hil or hil in path.parents:
            return True
    return False


@pytest.hookimpl(tryfirst=True)  # before xdist turns xdist_group marks into scopes
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not _names_hil_suite(config):
        hil = [item for item in items if _module(item).startswith(HIL_SUITE + "/")]
        if hil:
            config.hook.pytest_deselected(items=hil)
            items[:] = [item for item in items if item not in hil]
    for item in items:
        module = _module(item)
        realtime = module.endswith(REALTIME_MODULES)
        group = REALTIME_GROUP if realtime else item.nodeid if module.endswith(SPREAD_MODULES) else module
        item.add_marker(pytest.mark.xdist_group(group))
    # The real-time group first (a stable sort: modules stay whole and in order), so that with
    # --no-loadscope-reorder one worker starts on it at once: it is the longest unit of work,
    # and started last it would run alone at the end.
    items.sort(key=lambda item: not _module(item).endswith(REALTIME_MODULES))
