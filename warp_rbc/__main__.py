"""``python -m warp_rbc``: the ``warp-rbc`` command line."""

import sys

from .cli import main

sys.exit(main())
