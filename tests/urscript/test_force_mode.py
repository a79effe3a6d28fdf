"""force_mode behaves physically: the tool presses on an obstacle with the commanded force."""

from __future__ import annotations

import numpy as np
from urhil.emulator import config
from urhil.emulator.cell import Cell
from urhil.models.mjcf import SceneObject


def test_force_mode_presses_down_with_the_commanded_force():
    c = Cell(config.build(model="ur10e", clock="virtual", boot="running", control_port=None))
    arm = c.arms["left"]
    t = c.physics.site_pose_world("left_tool0")
    # A block 4 cm below the tool: force mode along Base -z (world -z) must find it and press.
    c.physics.add_object(SceneObject("block", "box", (0.1, 0.1, 0.05), pos=(t[0, 3], t[1, 3], t[2, 3] - 0.09)))
    z0 = arm.status.tcp_pose_actual[2]
    arm.run_program("press", (
        "def press():\n"
        "  force_mode(p[0,0,0,0,0,0], [0,0,1,0,0,0], [0,0,-20,0,0,0], 2, [0.1,0.1,0.05,0.5,0.5,0.5])\n"
        "  while True:\n"
        "    sync()\n"
        "  end\n"
        "end\n"))
    forces = []
    for _ in range(3000):  # 6 s
        c.cycle()
        forces.append(arm.status.tcp_force_actual[2])
    assert arm.status.runtime_state == 2, "the program stopped"
    assert arm.status.tcp_pose_actual[2] < z0 - 0.03  # it moved down to the block
    settled = np.array(forces[-500:])
    # The block pushes up on the tool with about the commanded 20 N.
    assert abs(np.mean(settled) - 20.0) < 3.0, np.mean(settled)
    assert np.std(settled) < 1.0  # and steadily, not chattering
    # x/y are not compliant: the TCP does not wander sideways.
    p0 = np.array(arm.status.tcp_pose_actual[:2])
    for _ in range(200):
        c.cycle()
    assert np.max(np.abs(np.array(arm.status.tcp_pose_actual[:2]) - p0)) < 2e-3
