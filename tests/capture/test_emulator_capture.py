"""An emulator process with --capture, real clients (ur_rtde receive and dashboard, a raw primary
connection sending a program), a dump through the control endpoint, then the files read back."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest
from urhil.emulator.capture.decode import decode_file

from tests.integration.wait import until

rtde_receive = pytest.importorskip("rtde_receive")
dashboard_client = pytest.importorskip("dashboard_client")
scapy_all = pytest.importorskip("scapy.all")

pytestmark = pytest.mark.integration

PROGRAM = b"def capture_probe():\n  textmsg(\"hello capture\")\n  sleep(0.05)\nend\n"


def _post(url: str, body: dict) -> dict:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


def _recv_until(sock: socket.socket, *wanted: bytes) -> bytes:
    """What the socket receives until every one of ``wanted`` has come."""
    sock.settimeout(0.05)
    out = bytearray()

    def arrived() -> bool:
        try:
            out.extend(sock.recv(65536))
        except TimeoutError:
            pass
        return all(w in out for w in wanted)
    until(arrived, 60, f"{wanted} on the primary port", poll=0)
    return bytes(out)


def _consistent_sample(rec) -> tuple[list[float], float]:
    """(actual_q, timestamp) of one package: two getters read the newest package twice, so keep
    a pair only if no package arrived in between."""
    while True:
        t0, q, t1 = rec.getTimestamp(), rec.getActualQ(), rec.getTimestamp()
        if t0 == t1:
            return q, t0


@pytest.fixture(scope="module")
def captured(tmp_path_factory):
    """One emulator run with every client; the dump's files and the decode of the left arm."""
    from tests.integration import emulator_process

    lease = emulator_process.SubnetLease.acquire()
    out = tmp_path_factory.mktemp("capture")
    emu = emulator_process.start("--model", "ur10e", "--boot", "running", "--arms", "1",
                                 "--hosts", lease.host(2), "--capture", str(out / "exit"))
    try:
        host = emu.endpoints["arm0"] if "arm0" in emu.endpoints else next(iter(emu.endpoints.values()))
        rec = rtde_receive.RTDEReceiveInterface(host, 500.0)
        dash = dashboard_client.DashboardClient(host)
        dash.connect()
        mode = dash.robotmode()
        prim = socket.create_connection((host, 30001), timeout=5)
        prim.sendall(PROGRAM)
        primary_bytes = _recv_until(prim, b"PROGRAM_XXX_STARTED", b"capture_probe")
        q, ts = _consistent_sample(rec)
        until(lambda: rec.getTimestamp() > ts + 0.3, 60, "0.3 s more of RTDE data")
        rec.disconnect()
        dash.disconnect()
        prim.close()
        reply = _post(emu.control.url + "/capture/dump", {"dir": str(out / "live")})
        yield {"out": out, "files": reply["files"], "q": q, "ts": ts, "mode": mode,
               "primary": primary_bytes, "emu": emu}
    finally:
        emu.stop()
        lease.release()


def test_the_dump_writes_one_pcap_per_arm_that_scapy_reads(captured):
    files = captured["files"]
    assert list(files) == ["arm0"] or len(files) == 1
    path = Path(next(iter(files.values())))
    assert path.exists() and Path(str(path) + ".json").exists()
    pkts = scapy_all.rdpcap(str(path))
    assert len(pkts) > 100
    tcp = [p for p in pkts if p.haslayer(scapy_all.TCP)]
    assert len(tcp) == len(pkts)
    syns = [p for p in tcp if p[scapy_all.TCP].flags == "S"]
    ports = {p[scapy_all.TCP].dport for p in syns}
    assert {29999, 30001, 30004} <= ports
    assert all(len(p[scapy_all.IP]) <= 65535 for p in tcp)
    # the per-packet scapy binding: RTDE segments from 30004 hold whole packages
    from urhil.emulator.capture import dissect

    segs = [p[scapy_all.TCP].payload for p in tcp if p[scapy_all.TCP].sport == 30004
            and len(p[scapy_all.TCP].payload)]
    assert segs and all(isinstance(s, dissect.RTDEFromRobotSegment) for s in segs)
    types = {chr(m.type) for s in segs for m in s.messages}
    assert {"V", "v", "O", "S", "U"} <= types


def test_decode_finds_rtde_setup_and_data_with_the_recipe(captured):
    path = next(iter(captured["files"].values()))
    r = decode_file(path)
    rtde = [m for m in r.messages if m.channel == "rtde"]
    kinds = [m.type.split()[0] for m in rtde]
    assert kinds[:2] == ["V", "V"]  # request, reply
    o_req = next(m for m in rtde if m.type.startswith("O") and m.to_robot)
    o_rep = next(m for m in rtde if m.type.startswith("O") and not m.to_robot)
    assert "actual_q" in o_req.summary["variables"] and "timestamp" in o_req.summary["variables"]
    assert o_req.summary["frequency"] == 500.0
    assert len(o_rep.summary["types"]) == len(o_req.summary["variables"])
    data = [m for m in rtde if m.type.startswith("U") and not m.to_robot]
    assert len(data) > 100
    assert all(not m.note for m in data)
    stamps = [m.summary["timestamp"] for m in data]
    assert all(b - a == pytest.approx(0.002, abs=1e-9) or b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert any(m.summary["timestamp"] == captured["ts"] for m in data)
    sample = next(m for m in data if m.summary["timestamp"] == captured["ts"])
    assert sample.summary["actual_q"] == pytest.approx(captured["q"], abs=1e-12)


def test_decode_finds_dashboard_lines_version_and_program_started(captured):
    path = next(iter(captured["files"].values()))
    r = decode_file(path)
    dash = [m for m in r.messages if m.channel == "dashboard"]
    assert dash[0].type == "greeting" and dash[0].summary["line"].startswith("Connected")
    assert any(m.type == "command" and m.summary["line"] == "robotmode" for m in dash)
    assert any(m.type == "reply" and "RUNNING" in m.summary["line"] for m in dash)
    prim = [m for m in r.messages if m.channel == "primary"]
    version = [m for m in prim if m.type == "robot_message.version"]
    assert len(version) == 1 and version[0].summary["version"].startswith("5.15.")
    program = [m for m in prim if m.type == "program.def"]
    assert program and program[0].summary["name"] == "capture_probe"
    keys = [m for m in prim if m.type == "robot_message.key"]
    assert any(k.summary["title"] == "PROGRAM_XXX_STARTED" and k.summary["text"] == "capture_probe"
               for k in keys)
    assert any(m.type == "robot_state" and m.summary["robot_mode"] == "RUNNING" for m in prim)
    # what the raw client received is exactly what the capture holds for it
    down = b"".join(m.raw for m in prim if not m.to_robot)
    assert captured["primary"] and down.startswith(captured["primary"][:2000])


def test_the_cli_prints_lines_and_json(captured):
    path = next(iter(captured["files"].values()))
    cmd = [sys.executable, "-m", "urhil.cli", "capture", "decode", str(path)]
    text = subprocess.run(cmd + ["--channel", "dashboard"], capture_output=True, text=True,
                          timeout=120, check=True).stdout
    assert "greeting" in text and "robotmode" in text and "rtde" not in text.split("\n", 3)[-1]
    js = subprocess.run(cmd + ["--json", "--channel", "rtde"], capture_output=True, text=True,
                        timeout=120, check=True).stdout.splitlines()
    objs = [json.loads(x) for x in js]
    assert objs and all(o["channel"] == "rtde" for o in objs)
    assert any(o["type"].startswith("U") and "actual_q" in o["summary"] for o in objs)


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark is not installed")
def test_tshark_reads_the_capture_and_reassembles_the_dashboard_stream(captured):
    path = next(iter(captured["files"].values()))
    r = subprocess.run(["tshark", "-r", str(path), "-q", "-z", "conv,tcp"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert ":29999" in r.stdout and ":30004" in r.stdout
    bad = subprocess.run(["tshark", "-r", str(path), "-Y",
                          "tcp.analysis.lost_segment or tcp.analysis.retransmission or "
                          "tcp.analysis.out_of_order or tcp.checksum.status == 0 or "
                          "ip.checksum.status == 0 or _ws.malformed",
                          "-o", "tcp.check_checksum:TRUE", "-o", "ip.check_checksum:TRUE"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 0, bad.stderr
    assert bad.stdout.strip() == ""


def test_urhil_capture_dump_asks_the_running_cell(captured, tmp_path):
    url = captured["emu"].control.url
    r = subprocess.run([sys.executable, "-m", "urhil.cli", "capture", "dump", str(tmp_path),
                        "--control", url], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    files = json.loads(r.stdout)["files"]
    assert [Path(p).parent for p in files.values()] == [tmp_path]
    with urllib.request.urlopen(url + "/capture", timeout=10) as resp:
        state = json.loads(resp.read())
    assert state["enabled"] is True and state["arms"][next(iter(files))]["records"] > 0


def test_the_capture_is_also_written_on_exit(captured):
    emu = captured["emu"]
    emu.stop()
    exit_dir = captured["out"] / "exit"
    files = sorted(exit_dir.glob("*.pcap"))
    assert len(files) == 1
    r = decode_file(files[0])
    assert any(m.channel == "dashboard" for m in r.messages)
