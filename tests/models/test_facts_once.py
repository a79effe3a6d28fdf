"""Each UR fact is written once, in models/: a second copy elsewhere in the package fails here.

The checks read the package's source (not tests or benches, which restate facts on purpose as
independent oracles) and look for the copies that are cheap to recognise: the UR port numbers,
the RTDE type names, the texts of the wire conventions, the HOME pose, and enumerations or
name tables that restate one of models' enums.
"""

from __future__ import annotations

import ast
import math
import sys
from enum import Enum
from pathlib import Path

import pytest
from urhil.models import dashboard, lockstep, primary, rtde, safety, ur_enums
from urhil.models.params import HOME_Q
from urhil.models.ports import PORTS

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ("emulator", "controller", "scenarios", "urhil", "models")


def _modules(skip_models: bool = True) -> list[tuple[str, ast.Module]]:
    out = []
    for top in PACKAGE:
        if skip_models and top == "models":
            continue
        for path in sorted((ROOT / top).rglob("*.py")):
            out.append((str(path.relative_to(ROOT)), ast.parse(path.read_text(), str(path))))
    return out


MODULES = _modules()


def _docstrings(tree: ast.Module) -> set[int]:
    """ids of the docstring constants (prose may name a fact)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def _constants(kind: type) -> list[tuple[str, int, object]]:
    out = []
    for name, tree in MODULES:
        docs = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and type(node.value) is kind and id(node) not in docs:
                out.append((name, node.lineno, node.value))
    return out


def test_the_ur_ports_are_numbers_only_in_models() -> None:
    ports = set(PORTS.values())
    found = [(f, line, v) for f, line, v in _constants(int) if v in ports]
    assert found == [], "UR port written outside models/ports.py (use models.ports.PORTS)"


def test_the_rtde_type_table_is_only_in_models() -> None:
    names = set(rtde.TYPES)
    found = [(f, line, v) for f, line, v in _constants(str) if v in names]
    assert found == [], "an RTDE type name outside models/rtde.py (read models.rtde.TYPES)"


def _wire_texts() -> set[str]:
    """Texts the two sides must agree on (command words, which a client sends by name, are not here)."""
    texts = {lockstep.LOCKSTEP_FIELD, lockstep.TICK_SOURCE, dashboard.GREETING, dashboard.UNLOCK_REFUSED,
             primary.PROGRAM_STARTED, primary.PROGRAM_STOPPED}
    texts |= {v.strip() for v in dashboard.REPLY_OK.values() if len(v.strip()) > 8}  # not "Stopped"
    texts |= {dashboard.ROBOT_MODE.strip(), dashboard.SAFETY_MODE.strip(), dashboard.SAFETY_STATUS.strip()}
    return texts


def test_the_wire_texts_are_only_in_models() -> None:
    texts = _wire_texts()
    found = [(f, line, v) for f, line, v in _constants(str) if v in texts]
    assert found == [], "a wire text of models/ written again (read it from models)"


def _value(node: ast.AST) -> float | None:
    """The number a constant expression such as ``-math.pi / 2`` stands for, else None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Attribute) and node.attr == "pi":
        return math.pi
    if isinstance(node, ast.Name) and node.id in ("pi", "HALF_PI"):
        return math.pi if node.id == "pi" else math.pi / 2
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        v = _value(node.operand)
        return None if v is None else -v
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Div, ast.Mult)):
        a, b = _value(node.left), _value(node.right)
        if a is None or b is None or (isinstance(node.op, ast.Div) and b == 0):
            return None
        return a / b if isinstance(node.op, ast.Div) else a * b
    return None


def test_the_home_pose_is_only_in_models() -> None:
    found = []
    for name, tree in MODULES:
        for node in ast.walk(tree):
            if isinstance(node, (ast.Tuple, ast.List)) and len(node.elts) == 6:
                values = [_value(e) for e in node.elts]
                if None not in values and max(abs(v - h) for v, h in zip(values, HOME_Q, strict=True)) < 1e-3:
                    found.append((name, node.lineno))
    assert found == [], "the HOME pose written outside models/params.py (use HOME_Q)"


MODEL_ENUMS: list[type[Enum]] = [
    e for m in (ur_enums, rtde, primary, dashboard) for e in vars(m).values()
    if isinstance(e, type) and issubclass(e, Enum) and e.__module__ == m.__name__]


def _restated(names: set[str]) -> type[Enum] | None:
    for e in MODEL_ENUMS:
        members = set(e.__members__)
        if len(names & members) >= 3 and len(names & members) >= len(names) / 2:
            return e
    return None


def test_no_enumeration_of_models_is_defined_again() -> None:
    found = []
    for name, tree in MODULES:
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                members = {t.id for s in node.body if isinstance(s, ast.Assign) for t in s.targets
                           if isinstance(t, ast.Name)}
                if (e := _restated(members)) is not None:
                    found.append((name, node.lineno, node.name, e.__name__))
            if isinstance(node, ast.Dict):
                values = {v.value for v in node.values if isinstance(v, ast.Constant) and isinstance(v.value, str)}
                if len(values) >= 3 and (e := _restated(values)) is not None:
                    found.append((name, node.lineno, "dict", e.__name__))
    assert found == [], "an enumeration of models/ restated (build it from the enum)"


def test_safety_masks_name_their_bits() -> None:
    """The masks hold what their names say (the emergency-stop mask once held VIOLATION)."""
    bits = ur_enums.SafetyBit
    assert safety.PROTECTIVE_STOP_MASK == 1 << bits.PROTECTIVE_STOPPED
    assert safety.EMERGENCY_STOP_MASK & (1 << bits.VIOLATION) == 0
    for mode in safety.EMERGENCY_STOP_MODES:
        assert safety.safety_status_bits(mode) & safety.EMERGENCY_STOP_MASK
    for mode in ur_enums.SafetyMode:
        if mode not in safety.EMERGENCY_STOP_MODES:
            assert not safety.safety_status_bits(mode) & safety.EMERGENCY_STOP_MASK, mode


@pytest.mark.parametrize("check", [test_the_ur_ports_are_numbers_only_in_models,
                                   test_the_rtde_type_table_is_only_in_models, test_the_wire_texts_are_only_in_models])
def test_the_checks_see_a_copy(check, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each scan finds a copy when there is one: a module holding one of each is caught."""
    copy = ast.parse('PORT = 30004\nT = "VECTOR6D"\nF = "input_int_register_47"\n')
    monkeypatch.setattr(sys.modules[__name__], "MODULES", [("copy.py", copy)])
    with pytest.raises(AssertionError):
        check()
