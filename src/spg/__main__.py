"""``python -m spg`` runs the ``spg`` command."""

import sys

from spg.cli import main

sys.exit(main())
