from __future__ import annotations

import pytest
from urhil.emulator import config


def test_default_cell_is_two_arms_on_their_own_loopback_addresses():
    cfg = config.build()
    assert [(a.arm.name, a.endpoint.host, a.base_xyz) for a in cfg.arms] == [
        ("left", "127.0.0.2", (-0.5, 0.0, 0.0)), ("right", "127.0.0.3", (0.5, 0.0, 0.0))]
    assert all(a.endpoint.port("rtde") == 30004 for a in cfg.arms)
    assert [str(a.arm.version) for a in cfg.arms] == ["3.15.8.106339"] * 2


def test_port_offset_mode_puts_arms_on_one_address():
    cfg = config.build(model="ur10e", arms=3, host="127.0.0.5", port_offset=100)
    assert [a.endpoint.port("dashboard") for a in cfg.arms] == [29999, 30099, 30199]
    assert {a.endpoint.host for a in cfg.arms} == {"127.0.0.5"}


def test_yaml_cell_file(tmp_path):
    f = tmp_path / "cell.yaml"
    f.write_text("model: ur10e\nclock: virtual\narms:\n"
                 "  - {name: a, host: 127.0.0.7, base_xyz: [-0.6, 0, 0]}\n"
                 "  - {name: b, host: 127.0.0.8, version: 5.11.1.108318}\n")
    cfg = config.load(str(f))
    assert cfg.clock == "virtual"
    assert [a.arm.name for a in cfg.arms] == ["a", "b"]
    assert cfg.arms[0].base_xyz == (-0.6, 0.0, 0.0)
    assert str(cfg.arms[1].arm.version) == "5.11.1.108318"


@pytest.mark.parametrize("text,message", [
    ("model: ur5\n", "model must be one of"),
    ("arms:\n  - {host: 10.0.0.2}\n  - {}\n", "not a loopback address"),
    ("arms:\n  - {host: 127.0.0.1}\n  - {}\n", "PC side"),
    ("arms:\n  - {host: 127.0.0.9}\n  - {host: 127.0.0.9}\n", "used twice"),
    ("model: ur10\narms:\n  - {version: 5.15.0}\n", "does not fit model"),
    ("arms:\n  - {colour: red}\n", "unknown keys"),
    ("speed: 3\n", "unknown keys"),
    ("arms: [1, 2]\n", "must be a mapping"),
    ("clock: fast\n", "clock must be"),
    (": : :\n", "not valid YAML"),
])
def test_bad_cell_files_get_clear_errors(tmp_path, text, message):
    f = tmp_path / "cell.yaml"
    f.write_text(text)
    with pytest.raises(config.ConfigError, match=message):
        config.load(str(f))


def test_missing_file():
    with pytest.raises(config.ConfigError, match="No such file"):
        config.load("/nonexistent/cell.yaml")
