"""`python -m pvi_cosim ...` is the `pvi-cosim` command."""

import sys

from pvi_cosim.app.cli import main

sys.exit(main())
