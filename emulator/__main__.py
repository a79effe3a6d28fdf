"""``python -m urhil.emulator``: the emulated cell in a process of its own (``urhil.emulator.main``)."""

import sys

from urhil.emulator.main import main

sys.exit(main())
