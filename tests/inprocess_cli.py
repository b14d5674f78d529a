"""``slider-chain ARGV`` run in the test's own process (fast: no interpreter start-up, the
numba kernels already loaded), with its stdout, stderr and exit status captured."""

from __future__ import annotations

import io
import warnings
from contextlib import redirect_stderr, redirect_stdout


def run(argv) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of the ``slider-chain`` command (``slider_chain_agents.cli.main``:
    the physics commands and the agents'); argparse's own errors (SystemExit) give their exit
    status too."""
    from slider_chain_agents import cli as c

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("always")
        try:
            rc = c.main([str(x) for x in argv])
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 2
    return rc, out.getvalue(), err.getvalue()
