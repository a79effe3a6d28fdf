"""Emulated sensors of the cell (they belong to the cell, not to an arm)."""
