"""The /faults routes of the control endpoint, the Python client and ``urhil fault``."""

from __future__ import annotations

import pytest
from urhil.emulator import config
from urhil.emulator.cell import Cell
from urhil.emulator.control_api import ControlServer
from urhil.emulator.control_client import ControlClient, ControlError
from urhil.emulator.faults.proxy import FaultProxy

from tests.faults.wire import fresh_host
from urhil.cli import main


@pytest.fixture
def served():
    c = Cell(config.build(model="ur10e", clock="realtime", boot="running", host=fresh_host(),
                          control_port=None))
    c.start()
    srv = ControlServer(c, "127.0.0.1", 0)
    srv.start()
    yield c, srv.url
    srv.stop()
    c.stop()


def test_routes_add_list_log_clear_and_errors(served):
    cell, url = served
    cc = ControlClient(url)
    fid = cc.add_fault(kind="latency", arm="left", channel="rtde", delay=0.02)
    sid = cc.add_fault({"kind": "speed_slider", "arm": "right", "fraction": 0.25})
    assert [f["id"] for f in cc.faults()] == [fid, sid]
    assert cell.arms["right"].status.speed_slider == 0.25
    log = cc.fault_log()
    assert [(e["id"], e["event"]) for e in log] == [(fid, "add"), (fid, "inject"), (sid, "add"), (sid, "inject")]
    assert log[1]["arm_time"]["left"] > 60 and log[1]["channels"] == ["rtde"]
    assert cc.clear_faults(sid) == [sid]
    assert cell.arms["right"].status.speed_slider == 1.0
    assert cc.fault_log(since=4)[0]["event"] == "clear"
    with pytest.raises(ControlError, match="400 latency: unknown parameter"):
        cc.add_fault(kind="latency", arm="left", dealy=1)
    with pytest.raises(ControlError, match="400 unknown fault kind"):
        cc.add_fault(kind="meteor", arm="left")
    with pytest.raises(ControlError, match="404 no fault 'f99'"):
        cc.clear_faults("f99")
    with pytest.raises(ControlError, match="400"):  # all or nothing
        cc.add_faults([{"kind": "stall", "arm": "left"}, {"kind": "stall", "arm": "nobody"}])
    assert [f["id"] for f in cc.faults()] == [fid]
    assert "latency" in cc.fault_kinds()
    cc.set_fault_seed(99)
    assert cell.faults.seed == 99
    assert cc.clear_faults() == [fid] and cc.faults() == []


def test_control_endpoint_and_proxy_refuse_non_loopback_addresses():
    with pytest.raises(ValueError, match="not loopback"):
        ControlServer(object(), "192.0.2.1", 0)
    with pytest.raises(ValueError, match="not loopback"):
        FaultProxy("127.0.0.2", listen="192.0.2.1")
    with pytest.raises(ValueError, match="not loopback"):
        FaultProxy("127.0.0.2", listen="127.0.0.9", reverse_host="192.0.2.1")


def test_cli_fault_commands(served, capsys):
    cell, url = served
    assert main(["fault", "add", "latency", "delay=0.02", "jitter=0.001", "--arm", "left",
                 "--channel", "rtde", "--duration", "30", "--control", url]) == 0
    fid = capsys.readouterr().out.strip()
    assert fid == "f1" and cell.faults.list()[0]["spec"]["delay"] == 0.02
    assert main(["fault", "add", "--json", '{"kind": "popup", "arm": "right", "text": "hi"}',
                 "--control", url]) == 0
    capsys.readouterr()
    assert main(["fault", "list", "--control", url]) == 0
    out = capsys.readouterr().out
    assert "f1  latency" in out and "f2  popup" in out  # a popup stays until cleared
    assert main(["fault", "log", "--control", url]) == 0
    out = capsys.readouterr().out
    assert "f1 latency inject [left] rtde both" in out and "f2 popup inject [right]" in out
    assert main(["fault", "clear", "--control", url]) == 0
    assert capsys.readouterr().out.split() == ["cleared", "f1", "cleared", "f2"]
    assert main(["fault", "add", "latency", "delay=oops", "--arm", "left", "--control", url]) == 2
    assert "delay must be a number" in capsys.readouterr().err
    assert main(["fault", "kinds", "--control", url]) == 0
    assert "controller_restart" in capsys.readouterr().out
