"""``python -m vnhost``: the same as the ``vnhost`` command."""

import sys

from .cli import main

sys.exit(main())
