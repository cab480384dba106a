"""``python -m qproll`` is the ``qproll`` command."""

import sys

from qproll.cli import main

sys.exit(main())
