"""CellRecorder: the cell into a rerun recording (a .rrd file, a live viewer, or both).

Theory of operation
-------------------
The recorder hangs on the cell's per-cycle hook (``Cell.attach_viz``) and runs on the cell's
thread, after physics and sensing, so everything it reads belongs to the same cycle.

* Once, at attach (and again if ``CellPhysics.add_object`` rebuilt the model): the geometry of
  every body that has geoms (capsules of the links, base cylinders, plate, table, scene
  objects) in its body frame, static poses of the bodies welded to the world, tool0 axes, and
  the names and styles of the plotted series.
* Every cycle (a few hundred ns): mode changes (robot, safety, runtime) and new fault log
  entries become TextLog events stamped with their own cycle.
* Every ``every`` cycles (default 50 Hz of controller time) a frame is copied into numpy
  buffers: the world pose of each moving body, q actual/target, the modes, the number of active
  faults, the relative pose of the two TCPs (right tool0 in left tool0) and, once
  ``hold_relative_pose()`` captured a reference, the error of that relative pose.
* Every ``batch`` frames the buffers go out as one Arrow record batch (``columns.py``), plus the
  recent TCP paths as line strips.

Timelines: ``controller_time`` (duration; 60 s + cycle x base period, the controller time of an
arm whose clock no fault has shifted) and ``cycle`` (sequence).
"""

from __future__ import annotations

import collections
import functools
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr
from urhil.emulator.viz import columns as col
from urhil.emulator.viz.scene import SceneBody, scene_bodies
from urhil.emulator.viz.viewer import DEFAULT_PORT, open_viewer

if TYPE_CHECKING:
    from urhil.emulator.cell import Cell

log = logging.getLogger(__name__)

BOOT_NS = 60_000_000_000  # emulator.cell.BOOT_UPTIME_S
MODE_NAMES = ("robot_mode", "safety_mode", "runtime_state")
_SOLID = rr.components.FillMode.Solid
_ARM_COLORS = ((230, 120, 40, 255), (40, 140, 230, 255), (60, 200, 90, 255), (200, 60, 200, 255))


def _rotvec(r: np.ndarray, q4: np.ndarray, out: np.ndarray) -> None:
    mujoco.mju_mat2Quat(q4, np.ascontiguousarray(r).ravel())
    mujoco.mju_quat2Vel(out, q4, 1.0)


class CellRecorder:
    """Record ``cell`` to ``path`` (.rrd) and/or a live viewer (``spawn``), on the cell's thread.

    every: cycles per frame (default: 50 Hz of controller time); batch: frames per send;
    path_seconds: length of the TCP paths; pair: the two arms of the relative TCP pose (default
    the first two); recording: a stream of the caller's (its sinks are kept unless path/spawn).
    Use as a context manager or call close(): it flushes and finalises the file.
    """

    def __init__(self, cell: Cell, every: int | None = None, spawn: bool = False,
                 path: str | Path | None = None, *, batch: int = 25, path_seconds: float = 5.0,
                 pair: tuple[str, str] | None = None, recording: rr.RecordingStream | None = None,
                 port: int = DEFAULT_PORT) -> None:
        self.cell = cell
        self.every = every or max(1, round(0.02 / cell.period))
        self.batch = max(1, batch)
        self.path = Path(path) if path is not None else None
        self.viewer_url: str | None = None
        sinks: list[Any] = []
        if self.path is not None:
            sinks.append(rr.FileSink(str(self.path)))
        if spawn:
            self.viewer_url = open_viewer(port)
            if self.viewer_url is not None:
                sinks.append(rr.GrpcSink(self.viewer_url))
        if recording is None and not sinks and not spawn:
            raise ValueError("CellRecorder needs path=, spawn=True or recording=")
        # Without a sink a stream buffers everything in memory: with no viewer and no file,
        # record nothing at all (and the cell runs as without a recorder).
        self.enabled = recording is not None or bool(sinks)
        if recording is None:
            recording = rr.RecordingStream("urhil")
        if sinks:
            recording.set_sinks(*sinks)
        self.rec = recording
        names = list(cell.arms)
        if pair is None and len(names) >= 2:
            pair = (names[0], names[1])
        self.pair = pair
        self._arms = [cell.arms[n] for n in names]
        self._names = names
        self._path_len = max(2, int(round(path_seconds / (self.every * cell.period))))
        self._hold: Any = None  # a request from any thread: "now", (R, p) or "release"
        self._ref: tuple[np.ndarray, np.ndarray] | None = None
        self._q4, self._v3 = np.empty(4), np.empty(3)
        self.frames = 0
        self.sample_ns: collections.deque[int] = collections.deque(maxlen=10_000)  # recent costs
        self.flush_ns: collections.deque[int] = collections.deque(maxlen=10_000)
        self._total_ns = 0  # everything since attach: frames, sends, events
        self.event_ns = 0
        self._closed = False
        if self.enabled:
            cell.call(self._attach).result(timeout=10)

    # -- public -------------------------------------------------------------------------
    def hold_relative_pose(self, reference: np.ndarray | None = None) -> None:
        """From the next frame on, log the relative TCP pose error against ``reference`` (a 4x4
        pose of the right tool0 in the left tool0), or against the relative pose of that frame."""
        if reference is None:
            self._hold = "now"
        else:
            t = np.asarray(reference, dtype=float)
            self._hold = (t[:3, :3].copy(), t[:3, 3].copy())

    def flush(self) -> None:
        """Send the buffered frames now (on the cell's thread, or once it is detached)."""
        self._flush()

    def close(self) -> None:
        """Detach from the cell, send what is buffered and close the sinks (flushes the file)."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        cell = self.cell
        if cell.alive and threading.current_thread() is not getattr(cell, "_thread", None):
            cell.call(cell.detach_viz).result(timeout=10)
        else:
            cell.detach_viz()
        self.flush()
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> CellRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stats(self) -> dict[str, float]:
        """Cost on the cell's thread, in us: sampling one frame, sending one batch (at most one
        per cycle), and everything (frames, batches, events) divided by the frames logged."""
        s, f = sorted(self.sample_ns), sorted(self.flush_ns)
        total = self._total_ns + self.event_ns
        return {"frames": self.frames,
                "sample_us_median": s[len(s) // 2] / 1e3 if s else 0.0,
                "send_us_median": f[len(f) // 2] / 1e3 if f else 0.0,
                "send_us_p99": f[int(len(f) * 0.99)] / 1e3 if f else 0.0,
                "send_us_max": f[-1] / 1e3 if f else 0.0,
                "per_frame_us": total / max(1, self.frames) / 1e3}

    # -- attach and static content ------------------------------------------------------
    def _attach(self) -> None:
        self._bind_model()
        self._log_static_series()
        self._modes: list[tuple[int, int, int] | None] = [None] * len(self._arms)
        for i in range(len(self._arms)):  # the modes at the start (and rerun's first-call costs)
            self._mode_event(i, self.cell.cycle_index)
        self._nlog = 0
        if self.cell.cycle_index % self.every == 0:
            self._sample(self.cell.cycle_index)  # the state at attach
        self.cell.attach_viz(self.on_cycle)

    def _bind_model(self) -> None:
        ph = self.cell.physics
        self._model, self._data = ph.model, ph.data
        ph._fresh()  # poses of the current state (CellPhysics runs mj_forward lazily)
        m, d = self._model, self._data
        prefixes = {a.name: a.prefix for a in self.cell.description.arms}
        bodies = scene_bodies(m, d, prefixes)
        self._dyn = [b for b in bodies if b.dynamic]
        self._dyn_ids = np.array([b.body_id for b in self._dyn], dtype=np.intp)
        self._tools = np.array([m.site(prefixes[n] + "tool0").id for n in self._names], dtype=np.intp)
        self._groups = self._make_groups()
        self._err_schema = pa.schema([*col.index_fields(), col.scalars_field("tcp_relative/error")])
        shape = (self.batch, len(self._arms), len(self._dyn))
        self._cur, self._spare = _Frames(*shape), _Frames(*shape)
        self._pending: list[Callable[[], None]] = []
        self._tcp = np.zeros((len(self._arms), self._path_len, 3))
        self._tcp_n = 0
        self._cols = col.Columns()
        self._log_static_scene(bodies)

    def _make_groups(self) -> list[_Group]:
        """The record batches of one sealed buffer, each sent in a cycle of its own."""
        groups = []
        for name in self._names:  # moving bodies of each arm, then the rest
            idx = [j for j, b in enumerate(self._dyn) if b.entity.startswith(f"world/{name}/")]
            groups.append(self._body_group(idx))
        arm_ids = {j for g in groups for j in g.bodies}
        rest = [j for j in range(len(self._dyn)) if j not in arm_ids]
        if rest:
            groups.append(self._body_group(rest))
        for a, (n, arm) in enumerate(zip(self._names, self._arms, strict=True)):
            fields = [col.scalars_field(f"arms/{n}/joints/{j}") for j in arm.params.joint_names]
            fields += [col.scalars_field(f"arms/{n}/{x}") for x in MODE_NAMES]
            groups.append(_Group(pa.schema([*col.index_fields(), *fields]), arm=a))
        fields = [col.scalars_field("faults/active")]
        if self.pair is not None:
            fields.append(col.scalars_field("tcp_relative/pose"))
        groups.append(_Group(pa.schema([*col.index_fields(), *fields])))
        return groups

    def _body_group(self, idx: list[int]) -> _Group:
        fields = col.index_fields()
        for j in idx:
            e = self._dyn[j].entity
            fields += [col.translation_field(e), col.quaternion_field(e)]
        return _Group(pa.schema(fields), bodies=idx)

    def _log_static_scene(self, bodies: list[SceneBody]) -> None:
        rec, m = self.rec, self._model
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for b in bodies:
            if not b.dynamic:
                rec.log(b.entity, rr.Transform3D(translation=b.pos, quaternion=rr.Quaternion(xyzw=b.quat_xyzw)), static=True)
            for kind, sh in b.shapes.items():
                size = np.array(sh.size)
                if kind == "capsules":
                    arch: Any = rr.Capsules3D(lengths=size[:, 1], radii=size[:, 0], translations=sh.pos,
                                              quaternions=sh.quat, colors=sh.rgba, fill_mode=_SOLID)
                elif kind == "cylinders":
                    arch = rr.Cylinders3D(lengths=size[:, 1], radii=size[:, 0], centers=sh.pos,
                                          quaternions=sh.quat, colors=sh.rgba, fill_mode=_SOLID)
                elif kind == "boxes":
                    arch = rr.Boxes3D(half_sizes=size, centers=sh.pos, quaternions=sh.quat, colors=sh.rgba,
                                      fill_mode=_SOLID)
                else:
                    arch = rr.Ellipsoids3D(half_sizes=size, centers=sh.pos, quaternions=sh.quat,
                                           colors=sh.rgba, fill_mode=_SOLID)
                rec.log(f"{b.entity}/{kind}", arch, static=True)
        by_id = {b.body_id: b for b in bodies}
        for sid in self._tools:
            body = by_id.get(int(m.site_bodyid[sid]))
            if body is None:
                continue
            q = m.site_quat[sid]
            rec.log(f"{body.entity}/tool0", rr.Transform3D(translation=m.site_pos[sid],
                                                           quaternion=rr.Quaternion(xyzw=[q[1], q[2], q[3], q[0]])),
                    rr.TransformAxes3D(0.1), static=True)

    def _log_static_series(self) -> None:
        rec = self.rec
        step = rr.components.InterpolationMode.StepAfter
        for n, a in zip(self._names, self._arms, strict=True):
            for j in a.params.joint_names:
                rec.log(f"arms/{n}/joints/{j}", rr.SeriesLines(names=["actual", "target"]), static=True)
            for x in MODE_NAMES:
                rec.log(f"arms/{n}/{x}", rr.SeriesLines(names=[x], interpolation_mode=step), static=True)
        rec.log("faults/active", rr.SeriesLines(names=["active faults"], interpolation_mode=step), static=True)
        if self.pair is not None:
            rec.log("tcp_relative/pose", rr.SeriesLines(names=["x", "y", "z", "rx", "ry", "rz"]), static=True)
            rec.log("tcp_relative/error", rr.SeriesLines(
                names=["dx", "dy", "dz", "|dp|", "drx", "dry", "drz", "|dr|"]), static=True)

    # -- the per-cycle hook -------------------------------------------------------------
    def on_cycle(self) -> None:
        k = self.cell.cycle_index  # the state is the one at the end of cycle k - 1 = start of k
        if self._pending:
            self._send_next()
        for i, a in enumerate(self._arms):
            s = a.status
            m = self._modes[i]
            if m is None or s.robot_mode != m[0] or s.safety_mode != m[1] or s.runtime_state != m[2]:
                self._mode_event(i, k)
        if len(self.cell.faults.log) != self._nlog:
            self._fault_events()
        if k % self.every == 0:
            self._sample(k)

    def _stamp(self, cycle: int) -> None:
        self.rec.set_time(col.TIMELINE, duration=np.timedelta64(BOOT_NS + cycle * self.cell.base_ns, "ns"))
        self.rec.set_time(col.SEQUENCE, sequence=cycle)

    def _mode_event(self, i: int, k: int) -> None:
        t0 = time.perf_counter_ns()
        s = self._arms[i].status
        new = (s.robot_mode, s.safety_mode, s.runtime_state)
        old = self._modes[i]
        self._modes[i] = (int(new[0]), int(new[1]), int(new[2]))
        parts = []
        for x, o, v in zip(MODE_NAMES, old or (None,) * 3, new, strict=True):
            if o is None or o != v:
                parts.append(f"{x} {type(v)(o).name if o is not None else '-'} -> {v.name}")
        normal = s.safety_mode.name in ("NORMAL", "REDUCED")
        self._stamp(k)
        self.rec.log(f"events/{self._names[i]}", rr.TextLog(f"{self._names[i]}: " + ", ".join(parts),
                                                            level="INFO" if normal else "WARN"))
        self.event_ns += time.perf_counter_ns() - t0

    def _fault_events(self) -> None:
        t0 = time.perf_counter_ns()
        entries = self.cell.faults.log
        for e in entries[self._nlog:]:
            self._stamp(int(e.get("cycle", self.cell.cycle_index)))
            arms = ",".join(e.get("arms", ())) or "-"
            text = f"{e['event']} {e['kind']} {e['id']} arms={arms}"
            if e.get("detail"):
                text += f" {e['detail']}"
            self.rec.log("events/faults", rr.TextLog(text, level="WARN" if e["event"] == "inject" else "INFO"))
        self._nlog = len(entries)
        self.event_ns += time.perf_counter_ns() - t0

    def _sample(self, k: int) -> None:
        t0 = time.perf_counter_ns()
        ph = self.cell.physics
        if ph.model is not self._model:  # add_object rebuilt the world
            self._flush()
            self._bind_model()
        ph._fresh()
        d, f = self._data, self._cur
        i = f.n
        f.t[i] = BOOT_NS + k * self.cell.base_ns
        f.c[i] = k
        np.take(d.xpos, self._dyn_ids, axis=0, out=f.pos[i])
        np.take(d.xquat, self._dyn_ids, axis=0, out=f.quat[i])
        for j, a in enumerate(self._arms):
            s = a.status
            f.q[i, j, :, 0] = s.q_actual
            f.q[i, j, :, 1] = s.q_target
            f.m[i, j] = (s.robot_mode, s.safety_mode, s.runtime_state)
        f.fa[i, 0] = sum(1 for x in self.cell.faults.faults.values() if x.active)
        np.take(d.site_xpos, self._tools, axis=0, out=self._tcp[:, self._tcp_n % self._path_len])
        self._tcp_n += 1
        if self.pair is not None:
            self._relative(f, i, k)
        f.n += 1
        self.frames += 1
        dt = time.perf_counter_ns() - t0
        self.sample_ns.append(dt)
        self._total_ns += dt
        if f.n == self.batch:
            self._seal()

    def _relative(self, f: _Frames, i: int, k: int) -> None:
        d = self._data
        a, b = self._names.index(self.pair[0]), self._names.index(self.pair[1])  # type: ignore[index]
        sa, sb = self._tools[a], self._tools[b]
        ra = d.site_xmat[sa].reshape(3, 3)
        r = ra.T @ d.site_xmat[sb].reshape(3, 3)
        p = ra.T @ (d.site_xpos[sb] - d.site_xpos[sa])
        f.rel[i, :3] = p
        _rotvec(r, self._q4, self._v3)
        f.rel[i, 3:] = self._v3
        hold, self._hold = self._hold, None
        if hold is not None:
            self._ref = None if hold == "release" else (r.copy(), p.copy()) if hold == "now" else hold
            self._stamp(k)
            self.rec.log("events/relative", rr.TextLog(
                "relative pose released" if self._ref is None else "relative pose held as reference"))
        f.held[i] = self._ref is not None
        if self._ref is not None:
            r0, p0 = self._ref
            dp = r0.T @ (p - p0)
            _rotvec(r0.T @ r, self._q4, self._v3)
            f.err[i] = (*dp, np.linalg.norm(dp), *self._v3, np.linalg.norm(self._v3))

    # -- sending ------------------------------------------------------------------------
    def _seal(self) -> None:
        """The current buffer is complete: queue its batches, one per cycle, and swap buffers."""
        f = self._cur
        if f.n == 0:
            return
        self._drain()  # normally done long ago (batch x every cycles since the last seal)
        m = min(self._tcp_n, self._path_len)
        f.paths = self._tcp[:, np.arange(self._tcp_n - m, self._tcp_n) % self._path_len]  # a copy
        self._pending = [functools.partial(self._send_group, f, g) for g in self._groups]
        self._pending.append(functools.partial(self._send_extras, f))
        self._pending.reverse()  # pop() from the end
        self._cur, self._spare = self._spare, f
        self._cur.n = 0

    def _send_next(self) -> None:
        t0 = time.perf_counter_ns()
        self._pending.pop()()
        dt = time.perf_counter_ns() - t0
        self.flush_ns.append(dt)
        self._total_ns += dt

    def _drain(self) -> None:
        while self._pending:
            self._send_next()

    def _flush(self) -> None:
        self._seal()
        self._drain()

    def _send_group(self, f: _Frames, g: _Group) -> None:
        n, c = f.n, self._cols
        arrays = c.index(f.t[:n], f.c[:n])
        if g.bodies:
            pos = c.fixed_many(f.pos[:n, g.bodies], col.VEC3)
            quat = c.fixed_many(f.quat[:n, g.bodies][:, :, [1, 2, 3, 0]], col.QUAT)  # (w,x,y,z) -> (x,y,z,w)
            for p, q in zip(pos, quat, strict=True):
                arrays += [p, q]
        elif g.arm is not None:
            arrays += c.scalars_many(f.q[:n, g.arm])
            arrays += c.scalars_many(f.m[:n, g.arm, :, None])
        else:
            arrays.append(c.scalars(f.fa[:n]))
            if self.pair is not None:
                arrays.append(c.scalars(f.rel[:n]))
        rr.send_record_batch(pa.RecordBatch.from_arrays(arrays, schema=g.schema), recording=self.rec)

    def _send_extras(self, f: _Frames) -> None:
        n, c = f.n, self._cols
        held = f.held[:n]
        if held.any():
            err = c.index(f.t[:n][held], f.c[:n][held]) + [c.scalars(f.err[:n][held])]
            rr.send_record_batch(pa.RecordBatch.from_arrays(err, schema=self._err_schema), recording=self.rec)
        self._stamp(int(f.c[n - 1]))
        for j, name in enumerate(self._names):
            self.rec.log(f"world/{name}/tcp_path", rr.LineStrips3D(
                [f.paths[j]], radii=0.004, colors=[_ARM_COLORS[j % len(_ARM_COLORS)]]))


class _Group:
    """One record batch per sealed buffer: moving bodies, or one arm's series, or the rest."""

    def __init__(self, schema: pa.Schema, bodies: list[int] | None = None, arm: int | None = None) -> None:
        self.schema = schema
        self.bodies = bodies or []
        self.arm = arm


class _Frames:
    """Up to ``rows`` sampled frames as numpy rows (two of them: one fills while one is sent)."""

    def __init__(self, rows: int, arms: int, bodies: int) -> None:
        self.n = 0
        self.t = np.zeros(rows, dtype=np.int64)  # controller time, ns
        self.c = np.zeros(rows, dtype=np.int64)  # cycle
        self.pos = np.zeros((rows, bodies, 3))
        self.quat = np.zeros((rows, bodies, 4))  # MuJoCo order (w, x, y, z)
        self.q = np.zeros((rows, arms, 6, 2))  # actual, target
        self.m = np.zeros((rows, arms, 3))  # robot mode, safety mode, runtime state
        self.fa = np.zeros((rows, 1))  # active faults
        self.rel = np.zeros((rows, 6))  # relative TCP pose (x, y, z, rotation vector)
        self.err = np.zeros((rows, 8))  # its error: dp, |dp|, dr, |dr|
        self.held = np.zeros(rows, dtype=bool)
        self.paths = np.zeros((arms, 0, 3))
