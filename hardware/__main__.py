"""``python -m hardware`` is the emulator (``python -m hardware.emulator``)."""

import sys

from hardware.emulator import main

sys.exit(main(sys.argv[1:]))
