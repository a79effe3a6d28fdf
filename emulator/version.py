"""The emulated controller's software version, which clients read and change behaviour by.

``SoftwareVersion`` (and the rule that 5.x is an e-Series) is a fact of UR's, in
``models.series``; the defaults below are the emulator's choice.
"""

from __future__ import annotations

from urhil.models.series import SoftwareVersion

__all__ = ["CB3_DEFAULT", "E_SERIES_DEFAULT", "SoftwareVersion"]

# Defaults chosen so every target client takes its modern code path: ur_rtde needs minor >= 4
# for the register ranges, urcl >= 3.14 / 5.x for its features.
CB3_DEFAULT = SoftwareVersion(3, 15, 8, 106339)
E_SERIES_DEFAULT = SoftwareVersion(5, 15, 0, 114234)
