"""A scenario: the cell, the controller task, a fault schedule timed on the carry, and oracles.

Faults are added once the carry has run ``trigger`` seconds of trajectory time (lockstep: while
the cell is held, starting ``at`` a cell time fixed by that cycle; real time: from a thread, so
the HTTP call never blocks the control loop); ``after``/``duration``/``repeat`` in a spec count
from that moment on the cell's clock. An oracle is a function of the run record
(``scenarios.runner.RunRecord``) returning a ``Verdict``: passed or not, and the figure it saw.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from urhil.scenarios.runner import RunRecord


@dataclass
class Verdict:
    ok: bool
    figure: str  # what was measured, with the bound


@dataclass(frozen=True)
class Oracle:
    name: str
    check: Callable[[RunRecord], Verdict]


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    faults: tuple[dict[str, Any], ...]
    oracles: tuple[Oracle, ...]
    model: str = "ur10e"
    clock: str = "lockstep"  # lockstep: replays identically with the same seed | realtime: the wall clock
    task: str = "carry"  # carry: the standard bimanual carry (recovering) | collide: a joint move into the other arm
    trigger: float = 0.5  # s of carry trajectory time when the faults are added
    tcp_speed: float = 0.25  # m/s
    max_recoveries: int = 2
    recover_timeout: float = 15.0  # s per recovery
    stale_after: float | None = 0.2  # s: supervisor's stale-state limit (None: the controller's 40 ms;
    # looser by default: on a loaded 2-CPU machine the real-time cell misses 100 ms now and then)
    tags: tuple[str, ...] = field(default_factory=tuple)
    known_failure: str | None = None  # a controller gap this scenario shows (the test expects the failure)
    length: float = 0.3  # m of the standard carry (left TCP along +y)
    emulator_args: tuple[str, ...] = ()  # extra `urhil emulate` flags (e.g. --depth-sensor)
    objects: tuple[dict[str, Any], ...] = ()  # scene objects added before the task (control endpoint /objects)
    pushes: tuple[dict[str, Any], ...] = ()  # {"name": object, **move request}, sent at the trigger
    obstacles: dict[str, Any] | None = None  # the controller's obstacles section (controller.config)


REGISTRY: dict[str, Scenario] = {}


def register(s: Scenario) -> Scenario:
    if s.name in REGISTRY:
        raise ValueError(f"scenario {s.name!r} registered twice")
    REGISTRY[s.name] = s
    return s


def get(name: str) -> Scenario:
    import urhil.scenarios.library  # noqa: F401 - fills the registry

    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"no scenario {name!r}; one of {', '.join(sorted(REGISTRY))}") from None


def all_scenarios() -> list[Scenario]:
    import urhil.scenarios.library  # noqa: F401

    return list(REGISTRY.values())
