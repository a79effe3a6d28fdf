"""`urhil emulate --depth-sensor` in its own process; the controller's cloud client receives the
clouds, and scene objects added and moved over the control endpoint show up in them."""

from __future__ import annotations

import re

import numpy as np
import pytest
from urhil.controller.perception.cloud_client import CloudClient

STEP_NS = 8_000_000  # CB3 cell


def _sensor_endpoint(proc) -> tuple[str, int]:
    for line in proc.lines:
        if m := re.match(r"sensor depth: depth (\d+)x(\d+) .* point clouds at (\S+):(\d+)", line):
            return m.group(3), int(m.group(4))
    raise AssertionError("no sensor line in:\n" + "".join(proc.lines))


def _near(points: np.ndarray, centre, half: float) -> int:
    return int(np.sum(np.all(np.abs(points - np.asarray(centre)) <= half + 0.01, axis=1)))


def _fresh(cc: CloudClient):
    """A cloud whose exposure began after everything the test did so far (the one in progress
    may have rows from before)."""
    last = cc.wait(timeout=20)
    assert last is not None, cc.stats()
    c = cc.wait(min_seq=last.seq + 2, timeout=20)
    assert c is not None, cc.stats()
    return c


def test_clouds_from_an_emulator_process_follow_the_objects(start_emulator):
    p = start_emulator("--boot", "running", "--depth-sensor", "--depth-noise", "0.002", "--depth-seed", "5")
    host, port = _sensor_endpoint(p)
    assert host.startswith("127.") and port == 30010
    (s,) = p.control.sensors()
    assert s["every_cycles"] == 12 and s["resolution"] == [160, 120] and s["endpoint"] == f"{host}:{port}"
    with CloudClient(host, port) as cc:
        first = _fresh(cc)
        assert (first.width, first.height) == (160, 120) and first.rolling and len(first) > 1000
        assert first.position == pytest.approx((0.0, 1.6, 2.0))
        # Controller time: every cloud exactly 12 cycles after the one before, dropped or not.
        later = cc.wait(min_seq=first.seq + 3, timeout=20)
        assert later is not None
        assert later.t_end_ns - first.t_end_ns == (later.seq - first.seq) * 12 * STEP_NS
        assert later.t_end_ns - later.t_start_ns == 11 * STEP_NS

        a, b = (-0.25, 0.6, 0.4), (0.3, 0.55, 0.7)
        p.control.add_object("crate", "box", [0.07] * 3, a, kinematic=True)
        c = _fresh(cc)
        assert _near(c.points, a, 0.07) > 30 and _near(c.points, b, 0.07) == 0
        p.control.move_object("crate", pos=list(b))
        c = _fresh(cc)
        assert _near(c.points, a, 0.07) == 0 and _near(c.points, b, 0.07) > 30
        p.control.remove_object("crate")
        c = _fresh(cc)
        assert _near(c.points, b, 0.07) == 0
        st = cc.stats()
        assert st["connects"] == 1 and st["format_errors"] == 0 and st["received"] >= 8
    assert p.proc.poll() is None  # the emulator is still running


def test_a_cell_file_with_a_conveyor_and_a_sensor(start_emulator, tmp_path):
    from urhil.emulator.process import SubnetLease

    lease = SubnetLease.acquire()
    try:
        cell = tmp_path / "cell.yaml"
        cell.write_text(
            "model: ur10e\nboot: running\n"
            f"arms:\n  - {{name: left, host: {lease.host(2)}}}\n  - {{name: right, host: {lease.host(3)}}}\n"
            "objects:\n"
            "  - {name: box1, shape: box, size: [0.06, 0.06, 0.06], pos: [-0.6, 0.6, 0.35], kinematic: true,\n"
            "     move: {waypoints: [{t: 2.0, pos: [0.6, 0.6, 0.35]}], loop: true}}\n"
            "sensors:\n  - {name: depth, resolution: [80, 60], rate: 20, see_arms: false, port: 30050}\n")
        p = start_emulator("--config", str(cell))
        host, port = _sensor_endpoint(p)
        assert (host, port) == (lease.host(2), 30050)
        (obj,) = p.control.objects()
        assert obj["name"] == "box1" and obj["moving"] == "waypoints"
        with CloudClient(host, port) as cc:
            c = _fresh(cc)
            assert (c.width, c.height) == (80, 60)
            t = (c.t_start_ns / 1e9 - 60.0) % 2.0  # where the box was when the exposure began
            assert c.t_end_ns - c.t_start_ns == 24 * 2_000_000  # 20 Hz on the 2 ms grid: 25 cycles
            x = -0.6 + 1.2 * t / 2.0
            box = c.points[(np.abs(c.points[:, 1] - 0.6) < 0.08) & (c.points[:, 2] > 0.2)]
            assert len(box) > 5
            assert abs(float(np.median(box[:, 0])) - x) < 0.15  # it moves 0.03 m per cloud
    finally:
        lease.release()
