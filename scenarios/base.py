"""A scenario: the cell, the controller task, a fault schedule timed on the carry, and oracles.

Faults are added once the carry has run ``trigger`` seconds of trajectory time (lockstep: while
the cell is held, starting ``at`` a cell time fixed by that cycle; real time: from a thread, so
the HTTP call never blocks the control loop); ``after``/``duration``/``repeat`` in a spec count
from that moment on the cell's clock. An oracle is a function of the run record
(``RunRecord``) returning a ``Verdict``: passed or not, and the figure it saw.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from urhil.controller.dual import CarryResult, DualArmController, RunResult
from urhil.controller.supervisor import Fault
from urhil.scenarios.tasks import CarryTask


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


@dataclass
class RunRecord:
    """Everything the oracles look at, gathered before the emulator stops."""

    scenario: Scenario
    seed: int
    c: DualArmController
    task: CarryTask
    clock: str = "lockstep"
    result: CarryResult | None = None
    runs: list[RunResult] = field(default_factory=list)  # the task's runs (carry and regrasp)
    error: str | None = None  # exception out of the task (e.g. a recovery that failed)
    injected_at: float | None = None  # host time (perf_counter) the faults were added
    injected_ids: list[str] = field(default_factory=list)
    faults: list[Fault] = field(default_factory=list)  # supervisor faults during the task
    states: dict[str, list[tuple[int, float, float]]] = field(default_factory=dict)  # (seq, t_ctrl, t_host)
    messages: dict[str, list[Any]] = field(default_factory=dict)  # primary robot messages per arm
    fault_log: list[dict] = field(default_factory=list)
    traces: dict[str, list[tuple[float, list[float]]]] = field(default_factory=dict)
    trace_cycles: dict[str, list[int]] = field(default_factory=dict)  # the cell cycle of every trace entry
    commands_from: int = 0  # index of the task's first command in c.commands
    t_task_start: float = 0.0  # host time the task started
    t_task_end: float = 0.0
    run_starts: list[float] = field(default_factory=list)  # host time of each run's first cycle
    run_starts_ctrl: list[float] = field(default_factory=list)  # left controller time of each run's first cycle
    injected_ctrl: float | None = None  # left controller time of the trigger cycle
    final_q: np.ndarray | None = None
    # Scene pushes sent: (push spec, controller time bounds of the cell cycle that started the
    # motion: equal in lockstep; real time: the loop's clock before the request and after the answer).
    pushes: list[tuple[dict, float, float]] = field(default_factory=list)
    obstacle_stats: dict[str, Any] = field(default_factory=dict)  # the monitor's and the feed's counts

    @property
    def control(self) -> RunRecord:  # relative_errors reads ``emu.control.trace``
        return self

    def trace(self, arm: str, since: float = 0.0, cycles: bool = False, cycle_from: int = 0) -> list[tuple]:
        return [(t, q, k) if cycles else (t, q)
                for (t, q), k in zip(self.traces[arm], self.trace_cycles[arm], strict=True)
                if t >= since and k >= cycle_from]

    @property
    def commands(self) -> list:
        return self.c.commands[self.commands_from:]

    @property
    def completed(self) -> bool:
        return self.result is not None and self.result.completed

    @property
    def lockstep(self) -> bool:
        return self.clock == "lockstep"

    def news_ctrl(self, f: Fault) -> float:
        """Controller time of a fault's news (lockstep: a state's time, or the loop's clock)."""
        if f.news_seq:
            return f.news_tctrl
        return self.c.sync.clocks[0].to_ctrl(f.news_at)
