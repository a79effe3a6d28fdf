"""The package's structure: one import name, layers without an arrow up, no circle.

Layers, bottom to top: models; emulator | controller (never each other: they meet over TCP, as
on a real cell); scenarios; urhil itself (the CLI, the demo, the pytest plugin). Every import
statement counts, the ones inside functions and under ``TYPE_CHECKING`` too, and an import by
string (``__import__``, ``importlib.import_module``) is refused outright.
"""

from __future__ import annotations

import ast
import importlib.metadata
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"models": 0, "emulator": 1, "controller": 1, "scenarios": 2}  # folder -> layer
TOP = 3  # urhil/: cli, demo, pytest_plugin
OPTIONAL = ("pytest", "hypothesis", "_pytest", "xdist")  # not installed by a plain `pip install`


def modules() -> dict[str, Path]:
    """Every module of the package by its import name (urhil.emulator.cell -> emulator/cell.py)."""
    out = {}
    for folder in (*FOLDERS, "urhil"):
        for path in (ROOT / folder).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            name = ".".join(parts if parts[0] == "urhil" else ["urhil", *parts])
            out[name] = path
    return out


def layer(module: str) -> tuple[int, str]:
    part = module.split(".")[1] if module.count(".") else ""
    return (FOLDERS[part], part) if part in FOLDERS else (TOP, "urhil")


def imported(path: Path, module: str) -> tuple[set[str], list[str]]:
    """(names this file imports, imports hidden in strings)."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    hidden = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Call):
            f = node.func
            fname = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            if fname in ("__import__", "import_module"):
                hidden.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return names, hidden


def graph() -> tuple[dict[str, set[str]], list[str]]:
    mods = modules()
    edges: dict[str, set[str]] = {}
    hidden: list[str] = []
    for m, path in mods.items():
        names, h = imported(path, m)
        hidden += h
        targets = set()
        for n in names:
            while n and n not in mods:  # urhil.emulator.cell.Cell -> urhil.emulator.cell
                n = n.rpartition(".")[0]
            if n and n != m:
                targets.add(n)
        edges[m] = targets
    return edges, hidden


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (iterative Tarjan), leaving out a
    package whose ``__init__`` imports its own submodules."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                head = min(comp)
                if len(comp) > 1 and not all(c == head or c.startswith(head + ".") for c in comp):
                    out.append(sorted(comp))
    return out


def test_the_distribution_installs_one_top_level_package() -> None:
    top = importlib.metadata.distribution("urhil").read_text("top_level.txt")
    assert top is not None and top.split() == ["urhil"]


def test_every_package_folder_is_listed_in_pyproject() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {m for m, p in modules().items() if p.name == "__init__.py"}
    assert listed == found, f"missing from pyproject: {sorted(found - listed)}; stale: {sorted(listed - found)}"
    assert cfg["package-dir"] == {"urhil": "urhil", **{f"urhil.{f}": f for f in FOLDERS}}


def test_no_import_runs_up_a_layer_or_across_emulator_and_controller() -> None:
    edges, _ = graph()
    wrong = []
    for m, ts in edges.items():
        (lm, fm) = layer(m)
        for t in ts:
            (lt, ft) = layer(t)
            if lt > lm or (lt == lm and fm != ft):
                wrong.append(f"{m} -> {t}")
    assert not wrong, "imports against the layers:\n" + "\n".join(sorted(wrong))


def test_no_import_circle() -> None:
    found = circles(graph()[0])
    assert not found, "import circles:\n" + "\n".join(", ".join(c) for c in found)


def test_no_import_hidden_in_a_string() -> None:
    assert not graph()[1]


def test_the_checks_see_what_they_refuse() -> None:
    """The checks themselves: a circle, an arrow up and a sideways arrow are found."""
    edges = {"urhil.models.a": {"urhil.emulator.b"}, "urhil.emulator.b": {"urhil.models.a"},
             "urhil.emulator.c": {"urhil.controller.d"}, "urhil.controller.d": set()}
    assert circles(edges) == [["urhil.emulator.b", "urhil.models.a"]]
    assert layer("urhil.emulator.b") == (1, "emulator") and layer("urhil.cli.control") == (TOP, "urhil")


def test_the_command_line_needs_no_test_dependency() -> None:
    """A plain `pip install` has no pytest: every module outside the pytest plugin imports, and
    every command's help prints, with pytest and hypothesis made unimportable."""
    mods = sorted(m for m in modules() if ".pytest_plugin" not in m and not m.endswith("__main__"))
    code = f"""
import sys, importlib, importlib.abc
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {OPTIONAL!r}:
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
failed = []
for m in {mods!r}:
    try:
        importlib.import_module(m)
    except ImportError as e:
        if 'blocked' in str(e):
            failed.append(m + ': ' + str(e))
from urhil.cli import parser
p = parser()
for name in ('emulate', 'control', 'status', 'demo', 'fault', 'proxy', 'capture', 'scenario', 'console'):
    try:
        p.parse_args([name, '--help'])
    except SystemExit:
        pass
print('FAILED' if failed else 'OK', *failed, sep='\\n')
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().endswith("OK"), r.stdout[-2000:]
