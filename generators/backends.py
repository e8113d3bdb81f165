"""Third-party backends kept quiet unless the user asks (``--verbose``).

Warp, under Anny's skinning, prints a start-up banner and a line per kernel load from Python,
and from C (straight to file descriptor 2) a warning on every machine without a CUDA driver.
None of it is the user's business on a normal run. ``cli.py --verbose`` sets
:data:`VERBOSE_ENV`, which worker processes inherit, and everything is shown again.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

VERBOSE_ENV = "HUMANSDF_VERBOSE"


def verbose() -> bool:
    """Whether backend chatter is wanted (``HUMANSDF_VERBOSE=1``)."""
    return os.environ.get(VERBOSE_ENV) == "1"


@contextlib.contextmanager
def silenced_output() -> Iterator[None]:
    """File descriptors 1 and 2 go to ``/dev/null`` for the block: what C libraries print
    there directly is dropped with what Python prints."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])


def init_warp() -> None:
    """Start Warp before anything imports it: quietly (warnings and errors only from then on),
    or with its banner on stderr when :func:`verbose`."""
    import warp

    if verbose():
        with contextlib.redirect_stdout(sys.stderr):
            warp.init()
        return
    warp.config.log_level = warp.LOG_WARNING
    with silenced_output():
        warp.init()
