"""``python -m dualarm``: the same command line as the ``dualarm`` console script."""

import sys

from dualarm.cli import entry

sys.exit(entry())
