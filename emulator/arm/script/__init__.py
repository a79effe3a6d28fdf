"""The arm side of the URScript interpreter: the host (``host``) and its built-in families."""

from urhil.emulator.arm.script.host import ArmHost, install_interpreter

__all__ = ["ArmHost", "install_interpreter"]
