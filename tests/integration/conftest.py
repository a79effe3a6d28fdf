"""Emulator processes for the integration tests: one per test (``start_emulator``), or one per
module and argument list, reused while it stays healthy (``shared_emulator``)."""

from __future__ import annotations

import pytest

from tests.integration import emulator_process

_FAILED = pytest.StashKey[bool]()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    if outcome.get_result().failed:
        item.stash[_FAILED] = True


def node_failed(item: pytest.Item) -> bool:
    """Whether the test's setup or call failed (known in its fixtures' teardown)."""
    return item.stash.get(_FAILED, False)


def _with_lease(args: tuple[str, ...], leases: list[emulator_process.SubnetLease]) -> tuple[str, ...]:
    """Give a cell without explicit addresses a loopback /24 of its own (127.0.N.2, .3, ...), so
    that tests in parallel processes (pytest -n, several suites at once) never collide on the
    fixed UR ports."""
    if "--host" in args or "--hosts" in args or "--config" in args:
        return args
    lease = emulator_process.SubnetLease.acquire()
    leases.append(lease)
    arms = int(args[args.index("--arms") + 1]) if "--arms" in args else 2
    return (*args, "--hosts", ",".join(lease.host(2 + i) for i in range(arms)))


@pytest.fixture
def start_emulator():
    """Start ``urhil emulate`` processes; all are stopped at the end of the test."""
    procs: list[emulator_process.EmulatorProcess] = []
    leases: list[emulator_process.SubnetLease] = []

    def _start(*args: str) -> emulator_process.EmulatorProcess:
        p = emulator_process.start(*_with_lease(args, leases))
        procs.append(p)
        return p

    yield _start
    for p in procs:
        p.stop()
    for lease in leases:
        lease.release()


class _Pool:
    """Emulator processes of one module, by argument list."""

    def __init__(self) -> None:
        self.cells: dict[tuple[str, ...], tuple[emulator_process.EmulatorProcess,
                                                list[emulator_process.SubnetLease]]] = {}

    def get(self, args: tuple[str, ...]) -> emulator_process.EmulatorProcess:
        hit = self.cells.get(args)
        if hit is not None and hit[0].proc.poll() is not None:
            self.drop(args)  # it died: the next test gets a new one
            hit = None
        if hit is None:
            leases: list[emulator_process.SubnetLease] = []
            try:
                hit = (emulator_process.start(*_with_lease(args, leases)), leases)
            except BaseException:
                for lease in leases:
                    lease.release()
                raise
            self.cells[args] = hit
        return hit[0]

    def drop(self, args: tuple[str, ...]) -> None:
        hit = self.cells.pop(args, None)
        if hit is not None:
            hit[0].stop()
            for lease in hit[1]:
                lease.release()

    def close(self) -> None:
        for args in list(self.cells):
            self.drop(args)


@pytest.fixture(scope="module")
def emulator_pool():
    """The module's emulator processes by argument list (``get``, ``drop``): for module-scoped
    fixtures that keep clients connected across tests (see ``shared_emulator``)."""
    pool = _Pool()
    yield pool
    pool.close()


@pytest.fixture
def shared_emulator(request: pytest.FixtureRequest, emulator_pool: _Pool):
    """``start_emulator`` for tests that can share a cell: the first test of the module that asks
    for an argument list starts the process, the next ones with the same arguments get it again.
    Each test must bring the cell to the state it needs first (faults cleared, modes, programs)
    instead of relying on what an earlier test left. A cell whose test failed is stopped, so a
    rerun or the next test starts from a fresh process."""
    used: list[tuple[str, ...]] = []

    def _get(*args: str) -> emulator_process.EmulatorProcess:
        used.append(args)
        return emulator_pool.get(args)

    yield _get
    if node_failed(request.node):
        for args in used:
            emulator_pool.drop(args)


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/integration" in str(item.fspath):
            item.add_marker(pytest.mark.integration)
