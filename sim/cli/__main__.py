"""``python -m sim.cli``: the ``hmrsim`` command without its console script."""

import sys

from sim.cli import main

sys.exit(main())
