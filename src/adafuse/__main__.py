"""``python -m adafuse``: the same as the ``adafuse`` command."""

import sys

from adafuse.cli import main

sys.exit(main())
