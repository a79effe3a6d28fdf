"""The two UR controller generations and the software versions that tell them apart.

A UR10 runs a CB3 controller with software 3.x, a UR10e an e-Series controller with software 5.x:
the major version alone names the generation. The generation fixes the control cycle (UR's
"Real-Time Data Exchange (RTDE) Guide": the controller updates at 125 Hz on CB3 and at 500 Hz on
the e-Series), which is also the highest RTDE output rate and the rate of the real-time interface.
A feature's availability is a pair of first versions, one per generation (``SoftwareVersion.at_least``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

E_SERIES_MAJOR = 5  # first software major version of the e-Series (CB3 runs 3.x)
CB3_CYCLE_NS = 8_000_000  # 125 Hz
E_SERIES_CYCLE_NS = 2_000_000  # 500 Hz
E_SERIES_CYCLE_S = E_SERIES_CYCLE_NS / 1e9


def is_e_series(major: int) -> bool:
    return major >= E_SERIES_MAJOR


def cycle_ns(major: int) -> int:
    """The control cycle of a controller running software ``major``.x, in ns."""
    return E_SERIES_CYCLE_NS if is_e_series(major) else CB3_CYCLE_NS


def cycle_s(major: int) -> float:
    """The control cycle in seconds (0.002 on the e-Series, 0.008 on CB3)."""
    return cycle_ns(major) / 1e9


def control_frequency(major: int) -> float:
    """Cycles per second: 500 Hz or 125 Hz, also the highest RTDE output frequency."""
    return 1e9 / cycle_ns(major)


Since = tuple[int, ...] | None  # first version with a feature; None: that generation never has it


@dataclass(frozen=True, order=True)
class SoftwareVersion:
    major: int
    minor: int
    bugfix: int = 0
    build: int = 0

    @classmethod
    def parse(cls, text: str) -> SoftwareVersion:
        if not re.fullmatch(r"\d+(\.\d+){1,3}", text.strip()):
            raise ValueError(f"software version must look like 5.15.0.114234, got {text!r}")
        parts = [int(p) for p in text.strip().split(".")] + [0, 0]
        return cls(*parts[:4])

    @property
    def is_e_series(self) -> bool:
        return is_e_series(self.major)

    @property
    def cycle_ns(self) -> int:
        return cycle_ns(self.major)

    @property
    def control_frequency(self) -> float:
        return control_frequency(self.major)

    def at_least(self, cb3: Since, e_series: Since) -> bool:
        """True if this version has a feature introduced in ``cb3`` (3.x) or ``e_series`` (5.x).

        ``None`` means the generation never got the feature.
        """
        bound = e_series if self.is_e_series else cb3
        if bound is None:
            return False
        return (self.major, self.minor, self.bugfix, self.build)[: len(bound)] >= tuple(bound)

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.bugfix}.{self.build}"
