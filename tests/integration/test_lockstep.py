"""Lockstep: on ``--clock lockstep`` the cell advances one cycle per answer of its lockstep clients."""

from __future__ import annotations

import time

from urhil.models.lockstep import LOCKSTEP_FIELD

from tests.integration.rtde_probe import RTDEProbe


def test_the_cell_waits_for_every_lockstep_client(start_emulator):
    # A silent client holds the clock for up to --lockstep-stall s of wall time before the cell
    # gives up on it: far beyond any host stall of this test between two answers.
    emu = start_emulator("--model", "ur10e", "--clock", "lockstep", "--boot", "running", "--lockstep-stall", "120")
    probes = {}
    for arm, host in emu.endpoints.items():
        p = RTDEProbe(host)
        p.setup(["timestamp", "actual_q"], 500.0)
        probes[arm] = (p, p.setup_inputs([LOCKSTEP_FIELD]))
        p.start()
    stamps: dict[str, list[float]] = {arm: [] for arm in probes}
    t0 = time.perf_counter()
    for i in range(500):
        for arm, (p, recipe) in probes.items():
            stamps[arm].append(p.next_data()[1])
            p.send_inputs(recipe, "i", i)
    wall = time.perf_counter() - t0
    for arm, ts in stamps.items():
        steps = [round((b - a) / 0.002, 6) for a, b in zip(ts, ts[1:], strict=False)]
        assert steps == [1.0] * len(steps), f"{arm}: not one cycle per answer: {steps[:10]}"
    # One time axis: both arms step together (the left client joined a few cycles earlier).
    offsets = {round(a - b, 9) for a, b in zip(stamps["left"], stamps["right"], strict=True)}
    assert len(offsets) == 1
    # Silence holds the clock. The left client joined first and reads one state behind the right
    # one: the cell waits for its answer to the state it has not read yet.
    p, recipe = probes["left"]
    pending = p.next_data()[1]
    assert abs(pending - stamps["right"][-1]) < 1e-9
    cycle = emu.control.status()["cycle"]
    time.sleep(0.3)  # the stimulus: the left client silent
    assert emu.control.status()["cycle"] == cycle  # no cycle without its answer
    p.send_inputs(recipe, "i", 0)
    for q, _ in probes.values():  # its answer is the next cycle, for both
        assert abs(q.next_data()[1] - (pending + 0.002)) < 1e-9
    print(f"lockstep: 500 cycles, 2 clients, {500 / wall:.0f} cycles/s")
    for p, _ in probes.values():
        p.close()
