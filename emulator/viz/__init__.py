"""Live view and recordings of a cell with rerun (the optional ``viz`` extra).

``CellRecorder(cell, path="run.rrd")`` records; ``spawn=True`` also opens a local viewer.
Imported lazily so that the emulator runs without rerun installed.
"""

from __future__ import annotations

from typing import Any

__all__ = ["CellRecorder"]


def __getattr__(name: str) -> Any:
    if name == "CellRecorder":
        try:
            from urhil.emulator.viz.recorder import CellRecorder
        except ImportError as e:  # rerun (rerun-sdk) missing
            raise ImportError(f"urhil.emulator.viz needs rerun-sdk (pip install 'urhil[viz]'): {e}") from e
        return CellRecorder
    raise AttributeError(name)
