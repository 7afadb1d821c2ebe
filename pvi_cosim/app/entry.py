"""The `pvi-cosim` process (console script and `python -m pvi_cosim`).

SIGINT and SIGTERM are handled (pvi_cosim.core.interrupts) from before the command's heavy imports
(numpy, fmpy, dask: about 0.2 s) until the process exits, and ignored once the command has chosen
its exit code: a signal at any moment after the interpreter has started ends the command with 130
and one line on stderr, never with a traceback or a bare 130/143 from the default handlers.
"""

from __future__ import annotations

import os
import sys

from pvi_cosim.core import interrupts
from pvi_cosim.core.errors import EXIT_INTERRUPTED


def run() -> None:
    rc: int | None = None
    try:
        with interrupts.installed(final=True) as flag:
            try:
                interrupts.checkpoint("imports")
                from pvi_cosim.app.cli import main

                rc = main()
                interrupts.checkpoint("exit")
            except KeyboardInterrupt:  # during the imports, before main's own handling
                if rc is None:
                    print(f"pvi-cosim: interrupted{flag.by}", file=sys.stderr)
                    rc = EXIT_INTERRUPTED
    except KeyboardInterrupt:  # in the last bytecodes, before the handlers were set to ignore
        rc = EXIT_INTERRUPTED if rc is None else rc
    if rc == EXIT_INTERRUPTED:
        # CPython remembers a KeyboardInterrupt that once left C-level code run by an import (even
        # one we caught) and would end the process by killing itself with SIGINT (exit -2) instead
        # of 130. Everything is cleaned up by now (context managers): leave with our own code.
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(rc)
    sys.exit(rc)
