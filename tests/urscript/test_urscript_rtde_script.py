"""The parser accepts ur_rtde 1.6.5's real control script, captured from the installed wheel."""

from __future__ import annotations

import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from urhil.emulator.urscript import CompileError, ast, parse

THREADS = {
    "stop_thread", "move_thread", "force_thread", "speed_thread", "servo_thread", "servoc_thread",
    "contact_thread", "jog_speed_thread",
}  # fmt: skip
FUNCTIONS = {
    "read_input_float_reg", "read_input_integer_reg", "write_output_float_reg", "write_output_integer_reg",
    "exec_move_path", "write_async_progress_register", "signal_async_operation_started",
    "signal_async_operation_finished", "reset_async_progress", "stop_async_move", "exec_stopl_stopj",
    "q_from_input_float_registers", "pose_from_input_float_registers", "pose_to_output_float_registers",
    "q_to_output_float_registers", "get_pose_translation", "get_pose_rotation", "scale_pose",
    "pose_is_null", "get_speed_wrt_base", "signal_ready", "signal_done_with_cmd", "rtde_cmd", "process_cmd",
}  # fmt: skip


def _calls(node: ast.Node) -> set[str]:
    return {n.func for n in ast.walk(node) if isinstance(n, ast.Call)}


def _commands(process_cmd: ast.FuncDef) -> list[int]:
    """The command codes of process_cmd's big if/elif chain, in order."""
    chain = next(s for s in process_cmd.body if isinstance(s, ast.If))
    codes = []
    for b in chain.branches:
        assert isinstance(b.cond, ast.Binary) and b.cond.op == "=="
        assert isinstance(b.cond.right, ast.Num)
        codes.append(int(b.cond.right.value))
    return codes


def test_capture_matches_documented_sizes(rtde_scripts: dict[str, str]) -> None:
    # ur-rtde-reverse-urscript.md 4.2: 1094 lines for 3.15, 1175 for 5.15.
    assert rtde_scripts["3.15"].count("\n") == 1094
    assert rtde_scripts["5.15"].count("\n") == 1175
    for text in rtde_scripts.values():
        assert text.startswith("def rtde_control():\n") and text.rstrip().endswith("\nend")
        assert "$" not in text  # version markers were rendered away by the client


@pytest.mark.parametrize("version", ["3.15", "5.15", "5.23"])
def test_script_parses_with_expected_structure(rtde_scripts: dict[str, str], version: str) -> None:
    script = parse(rtde_scripts[version])
    assert len(script.body) == 1
    prog = script.body[0]
    assert isinstance(prog, ast.FuncDef) and (prog.kind, prog.name, prog.params) == (
        "def",
        "rtde_control",
        [],
    )
    defs = {(f.kind, f.name) for f in script.functions()}
    assert {("thread", t) for t in THREADS} <= defs
    assert {("def", f) for f in FUNCTIONS} <= defs
    # The injected register offsets: three statements across two lines, values 0, 0 and 2.
    first = prog.body[:3]
    assert [type(s) for s in first] == [ast.Assign] * 3
    assert [(s.qualifier, s.target.id, s.value.value) for s in first] == [  # type: ignore[union-attr]
        ("global", "reg_offset_float", 0),
        ("global", "reg_offset_int", 0),
        ("global", "force_mode_type", 2),
    ]
    assert [(s.line, s.value.line) for s in first] == [(3, 4), (4, 5), (5, 5)]  # type: ignore[union-attr]
    # The main loop exists and ends on command 255.
    process_cmd = next(f for f in script.functions() if f.name == "process_cmd")
    codes = _commands(process_cmd)
    assert codes[:4] == [1, 2, 3, 4] and codes[-1] == 255 and len(set(codes)) == len(codes)
    loop = [s for s in prog.body if isinstance(s, ast.While)]
    assert loop and "process_cmd" in _calls(loop[-1]) and "sync" in _calls(loop[-1])


def test_version_specific_content(rtde_scripts: dict[str, str]) -> None:
    calls = {v: _calls(parse(t)) for v, t in rtde_scripts.items()}
    assert "get_steptime" not in calls["3.15"] and "get_steptime" in calls["5.15"]  # `$5.4` lines
    assert "get_jacobian" in calls["5.23"] and "get_jacobian" not in calls["5.15"]
    # 5.23 reads matrices with 2-D indexing m[row, col].
    two_d = [
        n for n in ast.walk(parse(rtde_scripts["5.23"])) if isinstance(n, ast.Index) and len(n.indices) == 2
    ]
    assert two_d and all(isinstance(n.target, ast.Name) for n in two_d)


def test_parameter_named_p_is_indexed_not_a_pose(rtde_scripts: dict[str, str]) -> None:
    script = parse(rtde_scripts["5.15"])
    scale = next(f for f in script.functions() if f.name == "scale_pose")
    assert [p.name for p in scale.params] == ["p", "factor"]
    first = scale.body[0]
    assert isinstance(first, ast.Assign) and isinstance(first.target, ast.Index)
    assert isinstance(first.target.target, ast.Name) and first.target.target.id == "p"
    translation = next(f for f in script.functions() if f.name == "get_pose_translation")
    ret = translation.body[0]
    assert isinstance(ret, ast.Return) and isinstance(ret.value, ast.PoseLit)


def test_parse_time(rtde_scripts: dict[str, str]) -> None:
    for version, text in rtde_scripts.items():
        t0 = time.perf_counter()
        for _ in range(5):
            parse(text)
        ms = (time.perf_counter() - t0) / 5 * 1000
        print(f"ur_rtde {version} script ({text.count(chr(10))} lines): parse {ms:.1f} ms")
        assert ms < 1000  # generous: only catches pathological regressions


@settings(max_examples=150, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_script_parses_or_reports(rtde_scripts: dict[str, str], data: st.DataObject) -> None:
    text = rtde_scripts["5.15"]
    start = data.draw(st.integers(0, len(text) - 1))
    length = data.draw(st.integers(0, 40))
    insert = data.draw(st.text(alphabet="()[],:=+-*/%<>!#\"' \nabcdefpxy0123456789.", max_size=6))
    mutated = text[:start] + insert + text[start + length :]
    try:
        parse(mutated)
    except CompileError as e:
        assert 1 <= e.line <= mutated.count("\n") + 1 and e.column >= 1
        assert e.primary_text().startswith("syntax_error_on_line:")
