"""urhil's pytest plugin: HIL suites that run against emulated arms by default and against real
arms when given their addresses. Registered through the ``pytest11`` entry point, so
``pip install urhil`` is enough.

One option set decides the target (as labgrid's environment file does):

    pytest                                   # an emulated UR10e cell, in its own process
    pytest --ur-model ur10                   # an emulated UR10 (CB3) cell
    pytest --ur-left 10.0.0.11 --ur-right 10.0.0.12 [--ur-allow-motion]   # real arms
    pytest --ur-left 10.0.0.11               # one real arm; the other is emulated
    pytest --ur-cell cell.yaml               # the same, from a cell file

Fixtures: ``ur_cell`` (the target cell: arm handles, and for emulated cells the emulator's
control client), ``ur_arm`` per-arm handles via ``ur_cell.arms``, ``ur_faults`` (the fault API:
everything on emulated arms; on real arms only network faults, through a fault proxy the plugin
puts in front of them). One cell serves the whole session (each xdist worker its own), as real
arms do: a test finds the arms as the last one left them (powered, moved) and brings them to the
state it needs; faults are cleared after every test, and an emulated cell whose process died is
started afresh. Markers say what a test needs; the plugin skips, with the reason, what a target
cannot run:

    @pytest.mark.emulated_only      the test inspects emulator internals or physics
    @pytest.mark.needs_motion       the test moves the arms (real arms: only with --ur-allow-motion)
    @pytest.mark.needs_safety_faults  the test injects safety faults (never on real arms)

Real-arm interlocks: motion needs --ur-allow-motion, a speed cap (--ur-speed-cap, default 0.1,
a fraction of the joint velocity limits) is exposed for the controller under test, protective
stops are never unlocked automatically, and safety faults are never injected.

Safe under pytest-xdist: every emulated cell leases a loopback /24 of its own (127.0.N.0/24),
so workers never share an address or port, and the plugin keeps no global state.
"""

from __future__ import annotations

import pytest

from urhil.pytest_plugin.cells import UrCell, open_cell


def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("urhil", "urhil hardware-in-the-loop target")
    g.addoption("--ur-left", metavar="IP", help="address of the real left arm (default: emulated)")
    g.addoption("--ur-right", metavar="IP", help="address of the real right arm (default: emulated)")
    g.addoption("--ur-cell", metavar="FILE", help="cell file naming the arms and their addresses")
    g.addoption("--ur-model", default="ur10e", choices=["ur10", "ur10e"],
                help="model of the emulated arms (default ur10e)")
    g.addoption("--ur-allow-motion", action="store_true",
                help="allow tests to move real arms (never needed for emulated ones)")
    g.addoption("--ur-speed-cap", type=float, default=0.1,
                help="speed cap on real arms, fraction of the joint velocity limits")
    g.addoption("--ur-evidence", metavar="DIR", default=None,
                help="where failing tests leave their evidence: a pcap per arm, a rerun recording, "
                     "the fault log and the emulator log (default: $TMPDIR/urhil-evidence)")
    g.addoption("--ur-no-evidence", action="store_true",
                help="do not capture traffic or record emulated cells (evidence costs a little time)")


def pytest_configure(config: pytest.Config) -> None:
    for line in (
        "emulated_only: needs an emulated arm (emulator internals, physics, virtual clock)",
        "needs_motion: moves the arms; on real arms only with --ur-allow-motion",
        "needs_safety_faults: injects safety faults; never on real arms",
    ):
        config.addinivalue_line("markers", line)


def _target_is_real(config: pytest.Config) -> bool:
    return bool(config.getoption("--ur-left") or config.getoption("--ur-right")
                or config.getoption("--ur-cell"))


def pytest_runtest_setup(item: pytest.Item) -> None:
    config = item.config
    if not _target_is_real(config):
        return
    if item.get_closest_marker("emulated_only"):
        pytest.skip("needs an emulated arm; the target has real arms")
    if item.get_closest_marker("needs_safety_faults"):
        pytest.skip("injects safety faults, which are never injected on real arms")
    if item.get_closest_marker("needs_motion") and not config.getoption("--ur-allow-motion"):
        pytest.skip("moves the arms: pass --ur-allow-motion to allow it on real arms")


class _SessionCell:
    """The session's cell, opened by the first test that asks for it."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self.cell: UrCell | None = None

    def get(self) -> UrCell:
        emulator = self.cell.emulator if self.cell is not None else None
        if emulator is not None and emulator.proc.poll() is not None:
            self.close()  # the emulator died (a test broke it): the next test gets a fresh one
        if self.cell is None:
            self.cell = open_cell(self.config)
        return self.cell

    def close(self) -> None:
        if self.cell is not None:
            self.cell.close()
            self.cell = None


@pytest.fixture(scope="session")
def _ur_session_cell(request: pytest.FixtureRequest):
    holder = _SessionCell(request.config)
    yield holder
    holder.close()  # an emulated cell writes its recording now: failed tests' evidence gets it


@pytest.fixture
def ur_cell(request: pytest.FixtureRequest, _ur_session_cell: _SessionCell):
    """The target cell: emulated in its own process unless real arms were given; one per session."""
    cell = _ur_session_cell.get()
    request.node._ur_cell = cell
    yield cell
    cell.faults.clear()


@pytest.fixture
def ur_faults(ur_cell: UrCell):
    """The fault API of the target (see ``UrCell.faults``); cleared after the test."""
    yield ur_cell.faults
    ur_cell.faults.clear()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    report = outcome.get_result()
    cell: UrCell | None = getattr(item, "_ur_cell", None)
    if cell is None or report.when != "call" or not report.failed:
        return
    base = item.config.getoption("--ur-evidence")
    directory = cell.collect_evidence(item.nodeid, base)
    if directory is not None:
        report.sections.append(("urhil evidence", f"evidence of {item.nodeid} in {directory}"))
        report.user_properties.append(("urhil_evidence", str(directory)))
