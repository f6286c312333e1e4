"""``python -m tiloop.cli``: the ``tiloop`` command."""

import sys

from tiloop.cli import main

sys.exit(main())
