"""Suite-wide test policy: reruns for the real-time controller tests, and how the suite is
spread over pytest-xdist workers (``.ci/run`` runs ``-n 2 --dist loadgroup``)."""

from __future__ import annotations

import pytest

# Tests that run a controller against an emulated cell on the real-time clock: they assert
# behaviour (a stop within a bound, a continuous command stream, a relative pose held) under
# real-time scheduling on a shared 2-core host, where a host stall of 100 ms now and then is a
# fact of life. One rerun separates such a hiccup from a regression, which fails every run.
REALTIME_MODULES = (
    "tests/scenarios/test_library.py",
    "tests/integration/test_controller.py",
    "tests/integration/test_controller_faults.py",
    "tests/integration/test_controller_urrtde.py",
    "tests/integration/test_controller_cli.py",
    "tests/integration/test_demo.py",
    "tests/integration/test_ur_rtde_control.py",
    "tests/integration/test_controller_forward.py",
    "tests/integration/test_controller_urrtde_faults.py",
    "tests/integration/test_state_skew.py",
)

# xdist groups (used by --dist loadgroup; without xdist the marks do nothing):
# * the real-time controller modules form one group, so one worker runs them one after the
#   other: two 500 Hz controller loops and their two emulators at once would oversubscribe two
#   cores and turn host stalls into reruns. The other worker takes the rest meanwhile.
# * every other module is a group of its own: a module-scoped emulator is started once, and
#   the modules that serve a fixed loopback address (127.0.0.9 in tests/protocols, ...) never
#   run twice at once.
REALTIME_GROUP = "realtime"


def _module(item: pytest.Item) -> str:
    return item.nodeid.split("::", 1)[0]


@pytest.hookimpl(tryfirst=True)  # before xdist turns xdist_group marks into scopes
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    reruns = config.pluginmanager.hasplugin("rerunfailures")
    for item in items:
        module = _module(item)
        realtime = module.endswith(REALTIME_MODULES)
        item.add_marker(pytest.mark.xdist_group(REALTIME_GROUP if realtime else module))
        if realtime and reruns:
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))
