"""One fault grammar, two front ends: ``urhil fault add WORDS`` and the console's ``add WORDS``
give the cell the same spec, and a bad word gets an error naming it in both."""

from __future__ import annotations

import io
import shlex

import pytest
from hypothesis import HealthCheck, given, settings
from urhil.emulator.control_api import ControlServer
from urhil.emulator.control_client import ControlClient
from urhil.emulator.faults.spec import spec_words

from tests.faults.specs import valid_spec
from tests.faults.wire import make_cell
from urhil.cli import main
from urhil.cli.console import Console

LATER = 1e6  # s: every fault added here waits far beyond the test


@pytest.fixture(scope="module")
def cell_url():
    cell = make_cell(servers=False)  # never stepped: the faults only wait
    srv = ControlServer(cell, "127.0.0.1", 0)
    srv.start()
    yield cell, srv.url
    srv.stop()


def _by_cli(cell, url, words, capsys) -> dict:
    cell.faults.clear()
    capsys.readouterr()
    assert main(["fault", "add", *words, "--control", url]) == 0, capsys.readouterr().err
    (fid,) = capsys.readouterr().out.split()
    (f,) = cell.faults.list()
    assert f["id"] == fid
    return f["spec"]


def _by_console(cell, url, line) -> dict:
    cell.faults.clear()
    out = io.StringIO()
    Console(ControlClient(url), stdin=io.StringIO(), stdout=out).onecmd(line)
    (f,) = cell.faults.list()
    assert out.getvalue() == f"added {f['id']}\n"
    return f["spec"]


EXAMPLES = [
    "latency arm=left channel=rtde direction=from_arm delay=0.02 jitter=0.005 duration=2",
    "drop arm=right channel=rtde channel=primary p=0.1 repeat.every=5 repeat.count=3",
    "protective_stop arm=left when.joint.index=1 when.joint.above=-1.2 code=150",
    "popup arm=* title='two words' 'text=\"true\"' seed=7 name=ask",
    "slice arm=left channel=socket:grip framing=fixed:8 size=4 types=[1,2]",
    "clock_drift arm=right ppm=-250.5 when.mode.safety=protective_stop",
]


@pytest.mark.parametrize("line", EXAMPLES)
def test_cli_and_console_give_the_same_spec_for_the_same_words(cell_url, capsys, line):
    cell, url = cell_url
    words = shlex.split(line) + [f"after={LATER}"]
    by_cli = _by_cli(cell, url, words, capsys)
    assert by_cli == _by_console(cell, url, "add " + shlex.join(words))
    assert by_cli["kind"] == words[0] and by_cli["after"] == LATER


@settings(max_examples=40, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(valid_spec())
def test_any_valid_spec_written_as_words_reaches_the_cell_unchanged_through_both(cell_url, capsys, raw):
    cell, url = cell_url
    raw = {**raw, "after": LATER}
    words = spec_words(raw)
    assert _by_cli(cell, url, words, capsys) == raw
    assert _by_console(cell, url, "add " + shlex.join(words)) == raw


def test_the_old_options_are_the_same_as_their_words(cell_url, capsys):
    cell, url = cell_url
    when = '{"joint": {"index": 1, "above": -1.2}}'
    old = _by_cli(cell, url, ["drop", "p=0.1", "--arm", "left", "--channel", "rtde", "--channel", "primary",
                              "--every", "5", "--count", "3", "--when", when, "--after", str(LATER)], capsys)
    new = _by_cli(cell, url, ["drop", "p=0.1", "arm=left", "channel=rtde", "channel=primary", "repeat.every=5",
                              "repeat.count=3", f"when={when}", f"after={LATER}"], capsys)
    assert old == new == {"kind": "drop", "p": 0.1, "arm": "left", "channel": ["rtde", "primary"],
                          "repeat": {"every": 5, "count": 3}, "when": {"joint": {"index": 1, "above": -1.2}},
                          "after": LATER}
    over_json = _by_cli(cell, url, ["p=0.2", "--json", '{"kind": "drop", "arm": "left", "p": 0.5}',
                                    f"after={LATER}"], capsys)
    assert over_json == {"kind": "drop", "arm": "left", "p": 0.2, "after": LATER}
    cell.faults.clear()


@pytest.mark.parametrize("line, message", [
    ("latency left", "'left' is not key=value"),
    ("latency dealy=1", "'dealy=1': latency has no field 'dealy'"),
    ("latency delay=1 delay=2", "'delay=2': delay is already given by 'delay=1'"),
    ("meteor arm=left", "unknown fault kind 'meteor'"),
    ("latency arm=left delay=oops", "latency: delay must be a number, got 'oops'"),  # checked by the cell
])
def test_a_bad_word_gets_the_same_error_naming_it_in_both(cell_url, capsys, line, message):
    cell, url = cell_url
    cell.faults.clear()
    capsys.readouterr()
    assert main(["fault", "add", *shlex.split(line), "--control", url]) == 2
    assert message in capsys.readouterr().err
    out = io.StringIO()
    Console(ControlClient(url), stdin=io.StringIO(), stdout=out).onecmd("add " + line)
    assert out.getvalue().startswith("error: ") and message in out.getvalue()
    assert cell.faults.list() == []


def test_help_shows_the_grammar_in_both(cell_url, capsys):
    with pytest.raises(SystemExit):
        main(["fault", "add", "--help"])
    cli_help = capsys.readouterr().out
    out = io.StringIO()
    Console(ControlClient(cell_url[1]), stdin=io.StringIO(), stdout=out).onecmd("help add")
    for text in (cli_help, out.getvalue()):
        assert "Fault grammar" in text and "repeat.every=5" in text


def test_file_and_words_together_are_refused(tmp_path, cell_url, capsys):
    f = tmp_path / "faults.json"
    f.write_text('[{"kind": "stall", "arm": "left", "after": 1e6}]')
    assert main(["fault", "add", "stall", "--file", str(f), "--control", cell_url[1]]) == 2
    assert "--file holds whole specs" in capsys.readouterr().err
    assert main(["fault", "add", "--file", str(f), "--control", cell_url[1]]) == 0
    assert [x["kind"] for x in cell_url[0].faults.list()] == ["stall"]
    cell_url[0].faults.clear()
