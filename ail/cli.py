"""How the project's commands end (`python -m ail.sweep`, `ail.status`, `ail.report`, ...)."""

import os
import sys
from collections.abc import Callable


def exit_with(command: Callable[[], int | None]) -> None:
    """Exit with `command()`'s status; where the reader of its output went away first (`| head`),
    with 0 and no traceback: it read what it wanted."""
    try:
        status = command()
        sys.stdout.flush()
    except BrokenPipeError:
        # Python flushes stdout once more at exit: pointed at /dev/null, that raises nothing.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        status = 0
    sys.exit(status)
