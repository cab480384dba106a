"""``python -m qproll.apps.compare`` is ``qproll compare``."""

import sys

from qproll.apps.compare.cli import main

sys.exit(main())
