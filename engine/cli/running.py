"""How a command body runs, for ``biped`` and ``bench`` alike: progress on or off, library
warnings as notes, and every way it can end mapped to one line on stderr and an exit code
(a :class:`~engine.errors.MotionError` its own, Ctrl-C 130, a closed pipe 141).
"""

from __future__ import annotations

import sys
from typing import Callable

from engine import progress
from engine.cli.output import show_warnings
from engine.errors import MotionError


def run_guarded(prog: str, quiet: bool, action: Callable[[], int]) -> int:
    """Run a command body the way every command line of ours does: library warnings as notes,
    progress unless quiet, and a :class:`MotionError` as one line on stderr with its exit code."""
    progress.set_quiet(quiet)
    show_warnings(prog)
    try:
        return action()
    except MotionError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `biped list DB | head`: the reader left; stop quietly, as SIGPIPE would
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
