"""`python -m pvi_cosim ...` is the `pvi-cosim` command."""

from pvi_cosim.app.entry import run

run()
