"""A deliberately failing HIL test leaves a pcap per arm that urhil capture decode (and tshark,
where installed) reads, and a .rrd that rerun opens."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

# A pytest of its own, without hypothesis' plugin (the suites it runs use none; its import is
# seconds of each run on a loaded host).
PYTEST = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:hypothesispytest"]

FAILING = '''
import time
import rtde_receive

def test_that_fails_on_purpose(ur_cell):
    r = rtde_receive.RTDEReceiveInterface(ur_cell.arms["left"].host)
    t0, end = r.getTimestamp(), time.monotonic() + 60
    while r.getTimestamp() < t0 + 0.05 and time.monotonic() < end:  # 25 packages or more on the wire
        time.sleep(0.01)
    q = r.getActualQ()
    r.disconnect()
    assert q == "not a joint vector"
'''


def rerun_env(tmp: Path) -> dict[str, str]:
    cfg, data = tmp / "cfg", tmp / "data"
    (cfg / "rerun").mkdir(parents=True)
    (cfg / "rerun" / "analytics.json").write_text(json.dumps({
        "analytics_enabled": False, "analytics_id": "0" * 32, "metadata": {},
        "config_file_path": str(cfg / "rerun" / "analytics.json"),
        "data_dir_path": str(data / "rerun" / "analytics")}))
    return {**os.environ, "XDG_CONFIG_HOME": str(cfg), "XDG_DATA_HOME": str(data)}


def test_a_failing_test_leaves_pcap_and_rrd(tmp_path):
    test_file = tmp_path / "test_fails.py"
    test_file.write_text(FAILING)
    evidence = tmp_path / "evidence"
    r = subprocess.run([*PYTEST, str(test_file),
                        "--ur-evidence", str(evidence)], capture_output=True, text=True, timeout=180,
                       cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "urhil evidence" in r.stdout
    [directory] = list(evidence.iterdir())
    names = {p.name for p in directory.iterdir()}
    assert {"left.pcap", "right.pcap", "cell.rrd", "faults.json", "emulator.log"} <= names, names

    decoded = subprocess.run([sys.executable, "-m", "urhil.cli", "capture", "decode", "--json",
                              str(directory / "left.pcap")], capture_output=True, text=True, timeout=120)
    assert decoded.returncode == 0, decoded.stderr
    types = [json.loads(line)["type"] for line in decoded.stdout.splitlines() if line.strip()]
    assert any(t.startswith("O ") for t in types) and sum(t.startswith("U ") for t in types) > 10, types[:20]

    if shutil.which("tshark"):
        t = subprocess.run(["tshark", "-r", str(directory / "left.pcap"), "-q", "-z", "io,stat,0"],
                           capture_output=True, text=True, timeout=120)
        assert t.returncode == 0, t.stderr

    import rerun_cli

    cli = Path(rerun_cli.__file__).parent / "rerun"
    v = subprocess.run([str(cli), "rrd", "verify", str(directory / "cell.rrd")], env=rerun_env(tmp_path),
                       capture_output=True, text=True, timeout=120)
    assert v.returncode == 0, v.stderr


FAILING_REAL = '''
import time
import rtde_receive

def test_that_fails_on_purpose_on_real_arms(ur_cell, ur_faults):
    ur_faults.add(kind="latency", arm="left", channel="rtde", direction="from_arm", delay=0.02)
    r = rtde_receive.RTDEReceiveInterface(ur_cell.arms["left"].host)
    t0, end = r.getTimestamp(), time.monotonic() + 60
    while r.getTimestamp() < t0 + 0.05 and time.monotonic() < end:  # 25 packages or more on the wire
        time.sleep(0.01)
    q = r.getActualQ()
    r.disconnect()
    assert q == "not a joint vector"
'''


def test_a_failing_test_on_real_arms_leaves_the_proxys_pcap(start_emulator, tmp_path):
    """Real-arm code path (arms given by address): the evidence is the fault proxy's view of its
    arm, a pcap of the arm side that urhil capture decode reads, and the proxy's fault log."""
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    test_file = tmp_path / "test_fails_real.py"
    test_file.write_text(FAILING_REAL)
    evidence = tmp_path / "evidence"
    r = subprocess.run([*PYTEST, str(test_file),
                        "--ur-left", emu.endpoints["left"], "--ur-right", emu.endpoints["right"],
                        "--ur-evidence", str(evidence)], capture_output=True, text=True, timeout=180,
                       cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    [directory] = list(evidence.iterdir())
    names = {p.name for p in directory.iterdir()}
    assert {"left.pcap", "faults-left.json"} <= names, names
    assert [e["kind"] for e in json.loads((directory / "faults-left.json").read_text())
            if e["event"] == "inject"] == ["latency"]
    decoded = subprocess.run([sys.executable, "-m", "urhil.cli", "capture", "decode", "--json",
                              str(directory / "left.pcap")], capture_output=True, text=True, timeout=120)
    assert decoded.returncode == 0, decoded.stderr
    types = [json.loads(line)["type"] for line in decoded.stdout.splitlines() if line.strip()]
    assert any(t.startswith("O ") for t in types) and sum(t.startswith("U ") for t in types) > 10, types[:20]
