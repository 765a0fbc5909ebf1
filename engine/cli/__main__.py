"""``python -m engine.cli``: the ``biped`` command, as the tests and the server harness run it."""

import sys

from engine.cli import main

sys.exit(main())
