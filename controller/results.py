"""What a run of the dual-arm controller leaves: the commands it sent, each run's result, and a
carry's (its runs, faults and recoveries). Shared by the streaming loop (controller.dual) and the
forwarding one (controller.forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from urhil.controller.supervisor import Fault

Array = NDArray[np.float64]


@dataclass
class Command:
    """One command as sent (kept for the tests' limit check and the figures)."""

    arm: int
    t_traj: float
    q: Array
    qd: Array


@dataclass
class RunResult:
    completed: bool
    fault: Fault | None = None
    cycles: int = 0
    t_end: float = 0.0  # trajectory time reached
    t_ctrl_start: float = 0.0  # reference arm's controller time at the start
    cost_ns: list[int] = field(default_factory=list)  # per-cycle loop cost (compute + send)
    skew: list[float] = field(default_factory=list)  # pair skew (controller-time spread) per cycle
    label: str = "run"  # "carry", "regrasp", "move"
    forward: Any = None  # execution forward: controller.forward.ForwardResult
    blocked: Any = None  # obstacles: the plan (controller.perception.replan.Plan) that stopped the run
    t_blocked: float = 0.0  # obstacles: trajectory time the stop along the path began
    detours: list = field(default_factory=list)  # obstacles: plans spliced in during the run
    taken: list = field(default_factory=list)  # obstacles: (kind, t_job, t_taken, t_splice, wall s) per plan


@dataclass
class CarryResult:
    completed: bool
    runs: list[RunResult]
    faults: list[Fault]
    recoveries: int
    obstacle_stops: int = 0  # runs stopped along the path for an obstacle
    reason: str = ""  # why a carry that did not complete gave up (obstacles)
