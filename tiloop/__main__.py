"""``python -m tiloop``: the ``tiloop`` command."""

import sys

from tiloop.cli import main

sys.exit(main())
