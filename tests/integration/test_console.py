"""``urhil console`` against a running cell: faults by name, status table."""

from __future__ import annotations

import io

from urhil.emulator.control_client import ControlClient

from urhil.cli.console import Console


def test_console_injects_lists_and_clears_faults_and_shows_status(start_emulator):
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    script = io.StringIO("status\nkinds\nadd protective_stop arm=left\nlist\nlog\nstatus\n"
                         "add latency arm=right channel=rtde delay=0.05\nclear\nlist\nbogus\nadd\nquit\n")
    out = io.StringIO()
    Console(ControlClient(emu.control.url), stdin=script, stdout=out).cmdloop()
    text = out.getvalue()
    assert "left     RUNNING    NORMAL" in text  # the first status table
    assert "protective_stop" in text and "latency" in text  # kinds
    assert "added f1" in text and "added f2" in text
    assert "PROTECTIVE_STOP" in text  # the second status table shows the stop on the left arm
    assert "cleared" in text and "no faults" in text
    assert "unknown command 'bogus'" in text and "error: add needs a fault kind" in text
    assert emu.control.status()["arms"]["left"]["safety_mode"] == "PROTECTIVE_STOP"
