"""``python -m kafsim.cli``: the ``kafsim`` command line (what the console script runs)."""

import sys

from kafsim.cli import main

sys.exit(main())
