"""``python -m urhil.cli``: the urhil command line."""

import sys

from urhil.cli import main

sys.exit(main())
