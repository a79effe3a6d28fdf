"""The rerun recorder on an in-process cell (virtual clock), read back with rerun's own reader."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402
from urhil.emulator import config  # noqa: E402
from urhil.emulator.arm.enums import SafetyMode  # noqa: E402
from urhil.emulator.cell import Cell  # noqa: E402
from urhil.emulator.viz import CellRecorder  # noqa: E402
from urhil.models.mjcf import SceneObject  # noqa: E402

from tests.integration.wait import controller_time, until_controller_time  # noqa: E402

TARGET = [0.4, -1.3, 1.4, -1.7, -1.4, 0.3]
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
          "wrist_3_joint")
LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")


def make_cell(model: str = "ur10e") -> Cell:
    return Cell(config.build(model=model, clock="virtual", boot="running", control_port=None))


def read(path: Path) -> dict[str, list]:
    """entity path -> its chunks' record batches (rerun's reader: the file must load)."""
    out: dict[str, list] = defaultdict(list)
    for c in RrdReader(path).stream().collect().stream():
        out[c.entity_path].append(c.to_record_batch())
    return out


def column(batches: list, name: str) -> list:
    """The values of a column over chunks; a one-instance row is unwrapped."""
    vals: list = []
    for b in batches:
        if name in b.schema.names:
            vals += [v[0] if isinstance(v, list) and len(v) == 1 else v for v in b.column(name).to_pylist()]
    return vals


def series(batches: list, timeline: str = "cycle") -> tuple[np.ndarray, np.ndarray]:
    """(times, values[rows, n]) of a Scalars entity, sorted by time."""
    t, v = [], []
    for b in batches:
        if "Scalars:scalars" in b.schema.names and timeline in b.schema.names:
            t += b.column(timeline).to_pylist()
            v += b.column("Scalars:scalars").to_pylist()
    order = np.argsort(t, kind="stable")
    return np.asarray(t)[order], np.asarray(v, dtype=float)[order]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, dict[str, list], CellRecorder, Cell]:
    path = tmp_path_factory.mktemp("viz") / "cell.rrd"
    c = make_cell()
    rec = CellRecorder(c, path=path)
    c.arms["left"].move_joints(TARGET, v=1.0, a=2.0)
    c.run_cycles(1500)  # 3 s: the move ends
    rec.hold_relative_pose()
    c.run_cycles(100)
    c.faults.add({"kind": "protective_stop", "arm": "left"})
    c.run_cycles(500)
    c.arms["right"].move_joints([-x for x in TARGET], v=1.0, a=2.0)
    c.run_cycles(500)
    rec.close()
    return path, read(path), rec, c


def test_the_file_is_a_complete_recording_rerun_loads(recorded):
    path, ents, rec, _ = recorded
    assert path.stat().st_size > 100_000
    assert rec.every == 10  # 50 Hz of controller time: every 10th 2 ms cycle
    assert rec.frames == 2600 // 10 + 1  # and the state at attach
    for arm in ("left", "right"):
        for link in LINKS:
            assert f"/world/{arm}/{link}" in ents and f"/world/{arm}/{link}/capsules" in ents
        assert f"/world/{arm}/base_link_inertia/cylinders" in ents
        assert f"/world/{arm}/tcp_path" in ents
        for j in JOINTS:
            assert f"/arms/{arm}/joints/{j}" in ents
        for m in ("robot_mode", "safety_mode", "runtime_state"):
            assert f"/arms/{arm}/{m}" in ents
    assert {"/world/base/boxes", "/events/faults", "/events/left", "/tcp_relative/pose",
            "/tcp_relative/error", "/faults/active"} <= set(ents)


def test_link_poses_are_the_physics_poses_on_the_controller_time_grid(recorded):
    _, ents, _, c = recorded
    b = ents["/world/left/wrist_3_link"]
    t = column(b, "controller_time")
    tr = column(b, "Transform3D:translation")
    assert len(t) == len(tr) == 261
    ns = np.array([x // np.timedelta64(1, "ns") for x in np.array(t, dtype="timedelta64[ns]")])
    assert np.all(np.diff(np.sort(ns)) == 20_000_000)  # 50 Hz, exact
    assert ns.min() == 60_000_000_000  # 60 s uptime at attach (cycle 0)
    last = np.asarray(tr[int(np.argmax(ns))])
    want = c.physics.data.xpos[c.physics.model.body("left_wrist_3_link").id]
    # the last frame is the state at the end of the last cycle
    assert np.max(np.abs(last - want)) < 1e-4


def test_joint_plots_show_target_and_actual_converging(recorded):
    _, ents, _, _ = recorded
    for j, q in zip(JOINTS, TARGET, strict=True):
        t, v = series(ents[f"/arms/left/joints/{j}"])
        assert v.shape == (261, 2)
        assert abs(v[-1, 0] - q) < 1e-3 and abs(v[-1, 1] - q) < 1e-3  # actual, target
        moving = v[(t > 100) & (t < 1000)]
        if abs(v[0, 0] - q) > 0.1:  # the target leads the actual position during the move
            assert np.max(np.abs(moving[:, 1] - moving[:, 0])) > 1e-4


def test_safety_mode_and_fault_timeline(recorded):
    _, ents, _, _ = recorded
    t, v = series(ents["/arms/left/safety_mode"])
    assert v[0, 0] == SafetyMode.NORMAL and v[-1, 0] == SafetyMode.PROTECTIVE_STOP
    stop_cycle = t[np.argmax(v[:, 0] == SafetyMode.PROTECTIVE_STOP)]
    assert 1600 <= stop_cycle <= 1620  # the fault was added at cycle 1600
    _, right = series(ents["/arms/right/safety_mode"])
    assert set(right[:, 0]) == {SafetyMode.NORMAL}
    faults = column(ents["/events/faults"], "TextLog:text")
    assert any("inject protective_stop" in x and "left" in x for x in faults)
    assert set(column(ents["/events/faults"], "cycle")) == {1600}  # add, inject, clear, remove
    left = column(ents["/events/left"], "TextLog:text")
    assert any("safety_mode NORMAL -> PROTECTIVE_STOP" in x for x in left)
    levels = column(ents["/events/left"], "TextLog:level")
    assert "WARN" in levels
    _, active = series(ents["/faults/active"])
    assert active.max() <= 1


def test_relative_pose_error_is_zero_while_held_still_then_grows(recorded):
    _, ents, _, _ = recorded
    t_pose, pose = series(ents["/tcp_relative/pose"])
    assert pose.shape == (261, 6)
    t_err, err = series(ents["/tcp_relative/error"])
    assert t_err.min() == 1510 and len(t_err) == 110  # from the first frame after hold_relative_pose()
    still = err[t_err < 2100]  # both arms at rest (the left one stopped)
    assert np.max(still[:, 3]) < 1e-5 and np.max(still[:, 7]) < 1e-5
    assert err[-1, 3] > 0.05  # the right arm moved away
    assert np.allclose(np.linalg.norm(err[:, :3], axis=1), err[:, 3])
    # the error at a frame is the pose change since the hold, in the held frame
    i0 = int(np.searchsorted(t_pose, t_err[-1]))
    j0 = int(np.searchsorted(t_pose, t_err[0]))
    assert np.linalg.norm(pose[i0, :3] - pose[j0, :3]) == pytest.approx(err[-1, 3], rel=1e-4)


def test_recorder_is_detached_after_close_and_costs_are_measured(recorded):
    _, _, rec, c = recorded
    assert "_viz_cycle" not in c.__dict__  # the class no-op again
    n = rec.frames
    c.run_cycles(100)
    assert rec.frames == n
    s = rec.stats()
    print(f"recorder costs: {s}")
    assert s["frames"] == n and s["sample_us_median"] > 0 and s["send_us_median"] > 0
    assert s["per_frame_us"] < 20_000  # sanity only; the figure is reported, not asserted


def test_a_held_object_added_mid_run_is_drawn_and_moves(tmp_path):
    path = tmp_path / "held.rrd"
    c = make_cell()
    with CellRecorder(c, path=path, batch=7):
        c.run_cycles(50)
        c.physics.add_object(SceneObject("held", "box", (0.05, 0.05, 0.05), (0.0, 0.8, 0.4), mass=0.5))
        c.run_cycles(300)  # it falls onto the table
    ents = read(path)
    assert "/world/scene/held/boxes" in ents and "/world/table/boxes" in ents
    z = [p[2] for p in column(ents["/world/scene/held"], "Transform3D:translation")]
    assert len(z) == 30 and z[0] > z[-1] + 0.1  # frames at cycles 60..350
    assert len(column(ents["/world/left/shoulder_link"], "Transform3D:translation")) == 36


def test_cb3_cell_records_at_about_50_hz(tmp_path):
    c = make_cell("ur10")
    with CellRecorder(c, path=tmp_path / "cb3.rrd") as rec:
        c.run_cycles(100)
    assert rec.every == 2 and rec.frames == 51  # 8 ms cycles: 62.5 Hz, cycles 0, 2, ..., 100


def test_viz_without_a_display_logs_why_and_the_cell_runs_on(tmp_path, monkeypatch, caplog):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    c = make_cell()
    with pytest.raises(ValueError):
        CellRecorder(c)  # nowhere to record to
    rec = CellRecorder(c, spawn=True, port=1)  # port 1: nothing listens there
    assert rec.viewer_url is None and not rec.enabled
    assert "no display" in caplog.text and "the cell runs on" in caplog.text
    assert "_viz_cycle" not in c.__dict__
    c.run_cycles(20)
    rec.close()
    # with a file as well, the file is still written
    rec = CellRecorder(c, spawn=True, path=tmp_path / "also.rrd", port=1)
    assert rec.enabled and rec.viewer_url is None
    c.run_cycles(40)
    rec.close()
    assert "/world/left/shoulder_link" in read(tmp_path / "also.rrd")


def _rerun_cli() -> Path:
    import rerun_cli

    return Path(rerun_cli.__file__).parent / "rerun"


def test_rerun_cli_verifies_the_file(recorded, tmp_path):
    path = recorded[0]
    # The CLI reads its analytics config from XDG_CONFIG_HOME: a private one, analytics off, so
    # that it never tries to reach its telemetry server (and says nothing of a first run).
    cfg, data = tmp_path / "cfg", tmp_path / "data"
    (cfg / "rerun").mkdir(parents=True)
    (cfg / "rerun" / "analytics.json").write_text(json.dumps({
        "analytics_enabled": False, "analytics_id": "0" * 32, "metadata": {},
        "config_file_path": str(cfg / "rerun" / "analytics.json"),
        "data_dir_path": str(data / "rerun" / "analytics")}))
    env = {**os.environ, "XDG_CONFIG_HOME": str(cfg), "XDG_DATA_HOME": str(data)}
    r = subprocess.run([str(_rerun_cli()), "rrd", "verify", str(path)], env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "verified without error" in r.stdout + r.stderr and "Welcome" not in r.stdout + r.stderr


def test_emulate_record_writes_the_file_on_ctrl_c(tmp_path):
    from urhil.emulator.process import SubnetLease, start

    path = tmp_path / "emulate.rrd"
    lease = SubnetLease.acquire()
    try:
        emu = start("--model", "ur10e", "--boot", "running", "--record", str(path),
                    "--hosts", f"{lease.host(2)},{lease.host(3)}")
        try:
            assert any(line.startswith(f"recording: {path}") for line in emu.lines)
            t0 = controller_time(emu, "left")
            until_controller_time(emu, t0 + 1.0, "left")  # 50 frames at 50 Hz of controller time
            emu.proc.send_signal(signal.SIGINT)
            assert emu.proc.wait(60) == 0
        finally:
            emu.stop()
    finally:
        lease.release()
    assert any(line.strip() == "stopped" for line in emu.lines), emu.lines
    ents = read(path)
    assert "/world/right/wrist_3_link" in ents and "/arms/left/joints/elbow_joint" in ents
    assert len(column(ents["/world/right/wrist_3_link"], "Transform3D:translation")) >= 25  # >= 0.5 s
