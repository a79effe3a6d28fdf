"""Moved into the package (the pytest plugin starts emulated cells the same way)."""

from urhil.emulator.process import EmulatorProcess, SubnetLease, start  # noqa: F401
