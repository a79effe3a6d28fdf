"""mypy over the whole urhil package, as installed: urhil.emulator is the emulator/ folder, and
so on (pyproject's package-dir). mypy maps module names to files by folders and cannot follow
setuptools' editable-install finder, so this builds the installed layout as a tree of symlinks
(.venv/typeview/urhil/...), runs ``mypy -p urhil`` there, and prints the repository's own paths.

    python .ci/typecheck.py [mypy options]      exit status: mypy's
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build_view(view: Path) -> dict[str, str]:
    """The symlink tree; returns {view prefix: repository prefix} for the paths mypy prints."""
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    if view.exists():
        shutil.rmtree(view)
    top = view / "urhil"
    top.mkdir(parents=True)
    prefixes = {}
    for entry in (ROOT / dirs["urhil"]).iterdir():
        if entry.name != "__pycache__":
            (top / entry.name).symlink_to(entry)
    for package, folder in dirs.items():
        if package != "urhil":
            sub = package.split(".", 1)[1]
            (top / sub).symlink_to(ROOT / folder)
            prefixes[f"urhil/{sub}/"] = f"{folder}/"
    prefixes["urhil/"] = f"{dirs['urhil']}/"
    return prefixes


def main() -> int:
    view = ROOT / ".venv" / "typeview"
    prefixes = build_view(view)
    cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
           "--cache-dir", str(ROOT / ".venv" / "mypy-cache"), "-p", "urhil", *sys.argv[1:]]
    r = subprocess.run(cmd, cwd=view, capture_output=True, text=True)
    pattern = re.compile("^(" + "|".join(re.escape(p) for p in prefixes) + ")", re.M)
    sys.stdout.write(pattern.sub(lambda m: prefixes[m.group(1)], r.stdout))
    sys.stderr.write(r.stderr)
    return r.returncode


if __name__ == "__main__":
    sys.exit(main())
