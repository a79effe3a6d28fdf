"""Sensors and objects in the cell file and on the command line."""

from __future__ import annotations

import subprocess
import sys

import pytest
from urhil.emulator import config


def _load(tmp_path, text: str) -> config.CellConfig:
    p = tmp_path / "cell.yaml"
    p.write_text(text)
    return config.load(str(p))


def test_sensors_get_ports_names_and_the_first_arms_host(tmp_path):
    cfg = _load(tmp_path, "arms:\n  - {host: 127.0.0.7}\n  - {host: 127.0.0.8}\n"
                          "sensors:\n  - {resolution: [64, 48], range: [0.5, 3]}\n  - {rate: 5, see_arms: false}\n")
    a, b = cfg.sensors
    assert (a.name, a.port, a.width, a.height, a.range_min, a.range_max) == ("depth", 30010, 64, 48, 0.5, 3.0)
    assert (b.name, b.port, b.rate, b.see_arms) == ("depth1", 30014, 5.0, False)  # 30011-13: UR ports
    assert a.host is None  # the cell binds it on 127.0.0.7


@pytest.mark.parametrize("entry,msg", [
    ("{colour: red}", "unknown sensor keys"),
    ("{type: lidar}", "unknown sensor type"),
    ("{hfov: 200}", "fields of view"),
    ("{resolution: [0, 10]}", "resolution"),
    ("{resolution: [2000, 1000]}", "at most"),
    ("{range: [2, 1]}", "range_min < range_max"),
    ("{noise: -1}", "noise"),
    ("{shutter: sideways}", "shutter"),
    ("{host: 192.0.2.1}", "not a loopback"),
    ("{port: 30004, host: 127.0.0.2}", "taken"),
    ("{rate: 0}", "rate"),
    ("{pos: 3}", "sensor 0"),
    ("{see_arms: 'no'}", "true or false"),
])
def test_bad_sensors_get_clear_errors(tmp_path, entry, msg):
    with pytest.raises(config.ConfigError, match=msg):
        _load(tmp_path, f"sensors:\n  - {entry}\n")


def test_objects_in_the_cell_file(tmp_path):
    cfg = _load(tmp_path, "objects:\n  - {name: crate, shape: box, size: [0.1, 0.1, 0.1], pos: [0, 0.7, 0.1],\n"
                          "     kinematic: true, move: {velocity: [0.1, 0, 0]}}\n"
                          "  - {name: ball, shape: sphere, size: [0.04], pos: [0.2, 0.8, 0.3], mass: 0.5}\n")
    assert [o.name for o in cfg.objects] == ["crate", "ball"] and cfg.objects[1].mass == 0.5
    assert cfg.object_moves == {"crate": {"velocity": [0.1, 0, 0]}}
    with pytest.raises(config.ConfigError, match="used twice"):
        _load(tmp_path, "objects:\n  - {name: a, shape: sphere, size: [0.1], pos: [0, 0, 1]}\n"
                        "  - {name: a, shape: sphere, size: [0.1], pos: [0, 0, 2]}\n")
    with pytest.raises(config.ConfigError, match="objects must be a list"):
        _load(tmp_path, "objects: {name: a}\n")


def test_the_cli_refuses_a_bad_resolution():
    r = subprocess.run([sys.executable, "-m", "urhil.cli", "emulate", "--depth-sensor", "--depth-resolution", "big",
                        "--control-port", "-1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--depth-resolution takes WxH" in r.stderr
