"""The emulated cell: N arms, one MuJoCo world, one clock, their servers; the one loop.

One cycle (the cell's base period is the shortest arm cycle: 2 ms with an e-Series arm, else
8 ms)::

    requests from other threads (control endpoint, tests) run
    network input: accept, read, decode -> arm requests (registers, programs, dashboard)
    each arm due this cycle: control (modes, program slot, motion -> servo reference)
    kinematic scene objects take their pose at this cycle's start time
    physics steps the whole cell (both arms, one world: arm-arm and arm-table contact is real)
    collisions -> protective stops; each arm due: sense (state -> ArmStatus)
    depth sensors cast this cycle's rows; a finished cloud goes to its clients
    outputs: RTDE at each client's rate, real-time every arm cycle, primary at 10 Hz
    the clock decides when the next cycle starts

Controller time of an arm is ``(boot_ticks + arm_tick) * step``, an exact tick grid that starts
above 40 s, as on a robot that booted a while ago (ur_client_library's boot check reads 2 s of
data when the uptime is below 40 s).

Cell time (objects' motions, sensors' timestamps) is the same grid at the base period:
``BOOT_UPTIME_S + cycle * period``, so scene motion and clouds replay exactly on a virtual clock.
"""

from __future__ import annotations

import collections
import concurrent.futures
import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.script import install_interpreter
from urhil.emulator.capture.cell_capture import CellCapture
from urhil.emulator.clock import LockstepClock, RealTimeClock, VirtualClock
from urhil.emulator.config import CellConfig
from urhil.emulator.faults import FaultManager
from urhil.emulator.physics import objects as objmod
from urhil.emulator.physics.world import CellPhysics
from urhil.emulator.sensors.depth import DepthSensor
from urhil.emulator.transport.pipe import Pipe
from urhil.emulator.transport.tcp import Reactor
from urhil.models.cell import ArmMount, CellDescription
from urhil.models.mjcf import SceneObject
from urhil.models.params import get_params

log = logging.getLogger(__name__)

PHYSICS_DT_NS = 2_000_000
BOOT_UPTIME_S = 60.0


class Cell:
    def __init__(self, config: CellConfig) -> None:
        self.config = config
        mounts = tuple(ArmMount(s.arm.name, s.arm.model, s.base_xyz, s.base_rpy) for s in config.arms)
        self.description = CellDescription(arms=mounts)
        self.physics = CellPhysics(self.description, timestep=PHYSICS_DT_NS / 1e9, objects=config.objects)
        arms: dict[str, EmulatedArm] = {}
        self._every: dict[str, int] = {}
        self.base_ns = min(s.arm.step_ns for s in config.arms)
        for s in config.arms:
            arm = EmulatedArm(s.arm, get_params(s.arm.model), self.physics)
            self._install_program_engine(arm)
            arms[arm.name] = arm
            self._every[arm.name] = s.arm.step_ns // self.base_ns
        self.arms: Mapping[str, EmulatedArm] = arms
        self.substeps = self.base_ns // PHYSICS_DT_NS
        self.period = self.base_ns / 1e9
        self.cycle_index = 0
        self._motions: dict[str, objmod.Motion] = {}  # kinematic objects on the move
        for name, req in config.object_moves.items():
            self._move_object(name, req)
        self.sensors = {s.name: DepthSensor(s, self.period) for s in config.sensors}
        self.sensor_services: dict[str, Any] = {}
        self.sensor_cpu_ns: collections.deque = collections.deque(maxlen=10000)  # per cycle, all
        self.clock: RealTimeClock | VirtualClock | LockstepClock
        if config.clock == "virtual":
            self.clock = VirtualClock(self.period)
        elif config.clock == "lockstep":
            self.clock = LockstepClock(self.period, self._lockstep_ready, self._pump)
        else:
            self.clock = RealTimeClock(self.period)
        self.faults = FaultManager(self)
        self.reactor = Reactor(pipe_factory=self.faults.pipe,
                               realtime=isinstance(self.clock, RealTimeClock))
        self.services: dict[str, dict[str, Any]] = {}
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        n = int(config.trace_seconds / self.period)
        self.traces: dict[str, collections.deque] = {a: collections.deque(maxlen=n) for a in self.arms}
        self.cycle_cpu_ns: collections.deque = collections.deque(maxlen=10000)
        self.boot_ticks = {name: int(round(BOOT_UPTIME_S * 1e9 / a.config.step_ns))
                           for name, a in self.arms.items()}
        self._servers_started = False
        for a in self.arms.values():  # a consistent status before the first cycle
            a.sense(self.boot_ticks[a.name], self.arm_time(a.name, 0))

    # ----------------------------------------------------------------------------------------
    def arm_time(self, name: str, arm_tick: int) -> float:
        return (self.boot_ticks[name] + arm_tick) * self.arms[name].config.step_ns / 1e9

    def start_servers(self) -> None:
        from urhil.emulator.services import build_services

        for s in self.config.arms:
            arm = self.arms[s.arm.name]
            self.services[arm.name] = build_services(arm)
            for channel, service in self.services[arm.name].items():
                self.reactor.listen(s.endpoint.host, s.endpoint.port(channel), service, arm.name, channel)
        from urhil.emulator.services.pointcloud import CELL, PointCloudService

        for name, sensor in self.sensors.items():
            svc = self.sensor_services[name] = PointCloudService(sensor)
            self.reactor.listen(*self.sensor_endpoint(name), svc, CELL, svc.channel)
        self._servers_started = True

    def sensor_endpoint(self, name: str) -> tuple[str, int]:
        spec = self.sensors[name].spec
        return spec.host or self.config.arms[0].endpoint.host, spec.port

    def endpoints(self) -> dict[str, dict[str, str]]:
        return {s.arm.name: {ch: f"{s.endpoint.host}:{s.endpoint.port(ch)}"
                             for ch in self.services.get(s.arm.name, {})}
                for s in self.config.arms}

    # ----------------------------------------------------------------------------------------
    def cycle(self) -> None:
        t0 = time.thread_time_ns()
        self._run_requests()
        self.faults.on_cycle()
        self.reactor.poll()
        k = self.cycle_index
        due = [a for name, a in self.arms.items() if k % self._every[name] == 0]
        for a in due:
            tick = k // self._every[a.name]
            a.control(tick, self.arm_time(a.name, tick))
        if self._motions:
            self._advance_objects(k)
        self.physics.step(self.substeps)
        self._collisions()
        if self.sensors:
            self._sense_depth(k)
        for a in due:
            tick = k // self._every[a.name] + 1  # the state at the end of this cycle
            now = self.arm_time(a.name, tick)
            a.sense(self.boot_ticks[a.name] + tick, now)
            self.traces[a.name].append((now, a.status.q_actual, k))
            for service in self.services.get(a.name, {}).values():
                service.on_cycle()
            a.outbox.clear()
        self.cycle_index += 1
        self._viz_cycle()
        dt = time.thread_time_ns() - t0
        self.cycle_cpu_ns.append(dt)
        for a in due:
            a.status.execution_time_ms = dt / 1e6

    def _install_program_engine(self, arm: EmulatedArm) -> None:
        """The URScript interpreter runs the arm's programs; sockets a program opens (reverse
        sockets) pass through fault pipes too."""
        install_interpreter(arm)
        assert arm.script_host is not None  # set by install_interpreter
        socks = arm.script_host.sockets
        if self.config.clock == "lockstep":  # a program's connect completes in the frame it opens
            socks.connect_wait = 2.0
        a = arm.name

        def pipe_for(name: str) -> Pipe:
            return self.faults.pipe(a, f"socket:{name}")

        def connect_allowed(name: str) -> bool:
            return self.faults.connect_allowed(a, f"socket:{name}")

        socks.pipe_for, socks.connect_allowed = pipe_for, connect_allowed

    def _lockstep_ready(self) -> bool:
        return not any(svc.waiting for svcs in self.services.values()
                       if (svc := svcs.get("rtde")) is not None)

    def _pump(self, timeout: float) -> None:
        self._run_requests()
        self.reactor.poll(timeout)

    def _collisions(self) -> None:
        for c in self.physics.contacts():
            if c.force <= min(a.config.contact_force_limit for a in self.arms.values()):
                continue
            for name in {n for n in (c.arm1, c.arm2) if n is not None}:
                arm = self.arms.get(name)
                if arm is not None and arm.modes.can_move and c.force > arm.config.contact_force_limit:
                    arm.protective_stop(code=153, argument=0,
                                        text=f"Collision detected ({c.body1} - {c.body2}, {c.force:.0f} N)")

    # ----------------------------------------------------------------------------------------
    def call(self, fn: Callable[[], Any]) -> concurrent.futures.Future:
        """Run ``fn`` on the cell's thread at the next cycle boundary (thread-safe)."""
        fut: concurrent.futures.Future = concurrent.futures.Future()
        if self._thread is None or threading.current_thread() is self._thread:
            try:
                fut.set_result(fn())
            except Exception as e:
                fut.set_exception(e)
            return fut
        self._requests.put((fn, fut))
        return fut

    def _run_requests(self) -> None:
        while True:
            try:
                fn, fut = self._requests.get_nowait()
            except queue.Empty:
                return
            try:
                fut.set_result(fn())
            except Exception as e:
                fut.set_exception(e)

    def run_cycles(self, n: int) -> None:
        for _ in range(n):
            self.cycle()

    def start(self) -> None:
        if not self._servers_started:
            self.start_servers()
        self._thread = threading.Thread(target=self._loop, name="urhil-cell", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        try:
            # Lockstep: bytes due between two cycles go out once the clients answered the cycle
            # (after its tick), so what a client sees at a cycle's end never depends on timing.
            lockstep = isinstance(self.clock, LockstepClock)
            while not self._stop.is_set():
                if not lockstep:
                    self.faults.between_cycles(self._stop)  # sub-cycle releases of held bytes
                if not self.clock.wait_for_cycle(self.cycle_index, self._stop):
                    break
                if lockstep:
                    self.faults.between_cycles(self._stop)
                self.cycle()
        except Exception:
            log.exception("cell loop crashed")
            raise
        finally:
            self._run_requests()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.reactor.close()

    # ----------------------------------------------------------------------------------------
    def trace(self, arm: str, since: float = 0.0, cycles: bool = False, cycle_from: int = 0) -> list[tuple]:
        """(controller time, q_actual) of arm's cycles since controller time ``since`` (and cell
        cycle ``cycle_from``); with ``cycles`` also the cell cycle, the one time axis of every arm:
        an arm's clock may be offset, drift or restart, the cell's cycles do not."""
        return [(t, q, k) if cycles else (t, q) for t, q, k in list(self.traces[arm])
                if t >= since and k >= cycle_from]

    def status_summary(self) -> dict[str, Any]:
        cpu = sorted(self.cycle_cpu_ns)
        out: dict[str, Any] = {
            "cycle": self.cycle_index, "period": self.period, "arms": {},
            "late_cycles": getattr(self.clock, "late_cycles", 0),
            "resyncs": getattr(self.clock, "resyncs", 0),
            "cycle_start_lateness_us": _percentiles(getattr(self.clock, "lateness", ()), 1e6),
            "cycle_cpu_us": {"median": cpu[len(cpu) // 2] / 1e3 if cpu else None,
                             "p99": cpu[int(len(cpu) * 0.99)] / 1e3 if cpu else None,
                             "samples": len(cpu)},
        }
        for name, a in self.arms.items():
            s = a.status
            out["arms"][name] = {
                "time": s.time, "robot_mode": s.robot_mode.name, "safety_mode": s.safety_mode.name,
                "runtime_state": s.runtime_state.name, "q_actual": list(s.q_actual),
                "q_target": list(s.q_target), "speed_slider": s.speed_slider,
                "motion_done": a.motion_done,
            }
        return out

    # -- scene objects and sensors ----------------------------------------------------------
    # The public methods are thread-safe: they run on the cell's thread between cycles.
    def cell_time_ns(self, cycle: int) -> int:
        return int(round(BOOT_UPTIME_S * 1e9)) + cycle * self.base_ns

    def _on_cell(self, fn: Callable[[], Any]) -> Any:
        return self.call(fn).result(timeout=10)

    def add_object(self, obj: SceneObject, move: dict | None = None) -> dict:
        """Add an object (rebuilds the world: tens of ms) and start its move, if any."""
        def run() -> dict:
            if move is not None and not obj.kinematic:
                raise ValueError(f"object {obj.name!r}: only a kinematic object takes a move")
            if move is not None:  # validated before the rebuild
                objmod.parse_move(move, obj.pos, objmod.rpy_to_quat(obj.rpy), 0.0)
            self.physics.add_object(obj)
            if move is not None:
                self._move_object(obj.name, move)
            return self._object_info(obj.name)
        return self._on_cell(run)

    def move_object(self, name: str, req: dict) -> dict:
        """A move request (emulator.physics.objects) for a kinematic object; a free one only
        takes a new pose (it is teleported, at rest)."""
        def run() -> dict:
            self._move_object(name, req)
            return self._object_info(name)
        return self._on_cell(run)

    def remove_object(self, name: str) -> None:
        def run() -> None:
            self.physics.remove_object(name)
            self._motions.pop(name, None)
        self._on_cell(run)

    def list_objects(self) -> list[dict]:
        return self._on_cell(lambda: [self._object_info(o.name) for o in self.physics.objects])

    def sensor_summary(self) -> list[dict]:
        def run() -> list[dict]:
            out = []
            for name, sensor in self.sensors.items():
                host, port = self.sensor_endpoint(name)
                svc = self.sensor_services.get(name)
                out.append({**sensor.summary(), "endpoint": f"{host}:{port}",
                            "clients": len(svc.conns) if svc else 0,
                            "dropped_frames": svc.dropped() if svc else 0})
            return out
        return self._on_cell(run)

    def _move_object(self, name: str, req: dict) -> None:
        obj = self.physics.object(name)
        pos, quat = self.physics.object_pose(name)
        motion = objmod.parse_move(req, tuple(pos), tuple(quat), self.cell_time_ns(self.cycle_index) / 1e9)
        if not obj.kinematic and not (obj.mass is not None and isinstance(motion, objmod.Hold)):
            raise ValueError(f"object {name!r} is {'free' if obj.mass else 'static'}: it takes "
                             "no velocity or waypoints (add it with kinematic true)")
        self._motions.pop(name, None)
        if isinstance(motion, objmod.Hold):
            self.physics.set_object_pose(name, motion.pos, motion.quat)
        else:
            self._motions[name] = motion

    def _object_info(self, name: str) -> dict:
        o = self.physics.object(name)
        pos, quat = self.physics.object_pose(name)
        m = self._motions.get(name)
        return {"name": o.name, "shape": o.shape, "size": list(o.size),
                "kind": "kinematic" if o.kinematic else "free" if o.mass is not None else "static",
                "pos": [float(x) for x in pos], "quat": [float(x) for x in quat],
                "moving": type(m).__name__.lower() if m is not None else None}

    def _advance_objects(self, k: int) -> None:
        t = self.cell_time_ns(k) / 1e9  # this cycle's start
        for name, m in list(self._motions.items()):
            pos, quat = m.pose(t)
            self.physics.set_object_pose(name, pos, quat, sync=False)
            if m.done(t):
                del self._motions[name]

    def _sense_depth(self, k: int) -> None:
        t0 = time.thread_time_ns()
        t_ns = self.cell_time_ns(k + 1)  # the state at the end of this cycle
        for name, sensor in self.sensors.items():
            cloud = sensor.on_cycle(self.physics, k, t_ns)
            if cloud is not None and (svc := self.sensor_services.get(name)) is not None:
                svc.publish(cloud)
        self.sensor_cpu_ns.append(time.thread_time_ns() - t0)

    # -- fault hooks (emulator.faults) ---------------------------------------------------------
    def restart_arm(self, name: str, uptime_s: float = BOOT_UPTIME_S) -> None:
        """A controller restart: the arm is as freshly booted, its controller time restarts at
        ``uptime_s``. Its connections and listeners are the fault layer's business."""
        arm = self.arms[name]
        arm.restart()
        tick = self.cycle_index // self._every[name]
        self.boot_ticks[name] = int(round(uptime_s * 1e9 / arm.config.step_ns)) - tick

    def shift_arm_ticks(self, name: str, ticks: int) -> None:
        """Offset an arm's controller clock by whole ticks (clock offset and drift faults)."""
        self.boot_ticks[name] += ticks

    # -- viz hooks (emulator.viz) -------------------------------------------------------------
    def _viz_cycle(self) -> None:
        """Called at the end of every cycle; a no-op until a recorder attaches."""

    def attach_viz(self, on_cycle: Callable[[], None]) -> None:
        """Run ``on_cycle`` at the end of every cycle, on the cell's thread (one recorder)."""
        self._viz_cycle = on_cycle  # type: ignore[method-assign]

    def detach_viz(self) -> None:
        self.__dict__.pop("_viz_cycle", None)

    # -- capture hooks (emulator.capture) ------------------------------------------------------
    @property
    def capture(self) -> CellCapture:
        """Traffic capture of this cell (off until ``capture.start()``)."""
        c = self.__dict__.get("_capture")
        if c is None:
            c = self.__dict__["_capture"] = CellCapture(self)
        return c


def _percentiles(values, scale: float) -> dict[str, float | None]:
    v = sorted(values)
    if not v:
        return {"median": None, "p99": None, "max": None, "samples": 0}
    return {"median": v[len(v) // 2] * scale, "p99": v[int(len(v) * 0.99)] * scale,
            "max": v[-1] * scale, "samples": len(v)}

