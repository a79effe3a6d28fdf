"""Fault classification and the stop order (pure: fake backends)."""

from __future__ import annotations

import dataclasses
import threading
import time

import pytest
from urhil.controller.hal.base import HalError
from urhil.controller.state import StateSync
from urhil.controller.supervisor import Supervisor, classify

from tests.controller.test_state import state


class FakeBackend:
    period = 0.002

    def __init__(self, name: str, log: list[str]) -> None:
        self.name, self.log = name, log
        self.state_link = self.control_link = True

    def hold(self) -> None:
        self.log.append(self.name)


def cell(**right_kw):
    log: list[str] = []
    bs = [FakeBackend("left", log), FakeBackend("right", log)]
    sync = StateSync(["left", "right"], [0.002, 0.002])
    for k in range(30):
        sync.on_state(state("left", k + 1, 60 + k * 0.002, 1 + k * 0.002, 0.0))
        sync.on_state(state("right", k + 1, 60 + k * 0.002, 1 + k * 0.002, 0.0, **(right_kw if k == 29 else {})))
    return bs, sync, log


NOW = 1 + 29 * 0.002 + 1e-4


@pytest.mark.parametrize(("kw", "kind"), [({"bits": 4, "safety_mode": 3}, "protective_stop"),
                                          ({"safety_mode": 7, "bits": 1 << 8}, "emergency_stop"),
                                          ({"robot_mode": 5}, "robot_mode"), ({}, None)])
def test_classify(kw: dict, kind: str | None) -> None:
    bs, sync, _ = cell(**kw)
    f = classify(bs[1], sync, 1, 0.04, NOW)  # type: ignore[arg-type]
    assert (f.kind if f else None) == kind


def test_links_and_staleness() -> None:
    bs, sync, _ = cell()
    assert classify(bs[0], sync, 0, 0.04, NOW + 0.1).kind == "stale"  # type: ignore[arg-type, union-attr]
    bs[0].control_link = False
    assert classify(bs[0], sync, 0, 0.04, NOW).kind == "control_link"  # type: ignore[arg-type, union-attr]
    bs[0].state_link = False
    assert classify(bs[0], sync, 0, 0.04, NOW).kind == "rtde_link"  # type: ignore[arg-type, union-attr]


def test_the_healthy_arm_is_stopped_first_and_auto_unlock_needs_an_emulated_cell() -> None:
    bs, sync, log = cell(bits=4, safety_mode=3)
    sup = Supervisor(bs, sync, emulated=True, auto_unlock=True)  # type: ignore[arg-type]
    f = sup.check(NOW)
    assert f is not None and f.arm == "right"
    sup.stop_all(f)
    assert log == ["left", "right"] and f.stopped_at >= f.news_at
    with pytest.raises(ValueError):
        Supervisor(bs, sync, auto_unlock=True)  # type: ignore[arg-type]


class Arm:
    """A fake arm whose RTDE states trail its real state by one package, as when an emergency
    stop ends the program and the program's socket closes before that cycle's state is out."""

    period = 0.002

    def __init__(self, name: str, log: list[str]) -> None:
        self.name, self.log = name, log
        self.state_link = self.control_link = True
        self.safety, self.robot, self.runtime = 1, 7, 2

    def hold(self) -> None:
        pass

    def power_up(self, timeout: float) -> None:
        if self.safety != 1:
            raise HalError(f"{self.name}: power on refused in safety mode {self.safety}")
        self.log.append(f"{self.name} power_up")
        self.robot = 7

    def stop_control(self) -> None:
        self.control_link = False

    def start_control(self) -> None:
        if self.safety != 1 or self.robot != 7:
            raise HalError(f"{self.name}: program did not start (safety {self.safety}, robot {self.robot})")
        self.log.append(f"{self.name} start_control")
        self.control_link, self.runtime = True, 2


def test_recovery_decides_on_states_newer_than_the_fault_and_names_the_cause() -> None:
    log: list[str] = []
    arms = [Arm("left", log), Arm("right", log)]
    sync = StateSync(["left", "right"], [0.002, 0.002])
    shown: list[tuple[int, int, int]] = [(1, 7, 2), (1, 7, 2)]  # what the next package of each arm shows
    stop = threading.Event()

    def feed() -> None:  # 500 Hz packages, each showing the arm as it was one package earlier
        k = 0
        while not stop.is_set():
            k += 1
            for i, a in enumerate(arms):
                sm, rm, rt = shown[i]
                st = dataclasses.replace(state(a.name, k, 60 + k * 0.002, time.perf_counter(), 0.0,
                                               safety_mode=sm, robot_mode=rm), runtime_state=rt)
                sync.on_state(st)
                shown[i] = (a.safety, a.robot, a.runtime)
            time.sleep(0.002)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        time.sleep(0.05)
        right = arms[1]
        right.safety, right.robot, right.runtime, right.control_link = 7, 3, 1, False  # e-stop: power cut
        sup = Supervisor(arms, sync, emulated=True, auto_unlock=True)  # type: ignore[arg-type]
        f = sup.check(sync.now())
        assert f is not None and f.kind == "control_link"  # the socket's news came first
        sup.stop_all(f)
        threading.Timer(0.15, lambda: setattr(right, "safety", 1)).start()  # released: power still off
        sup.recover(timeout=5.0)
        assert log == ["right power_up", "right start_control"]
        assert f.cause.startswith("emergency_stop") and "then emergency_stop" in str(f)
    finally:
        stop.set()
        feeder.join()
