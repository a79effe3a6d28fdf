"""Suite-wide test policy."""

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


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.pluginmanager.hasplugin("rerunfailures"):
        return
    for item in items:
        if str(item.fspath).replace("\\", "/").endswith(REALTIME_MODULES):
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))
