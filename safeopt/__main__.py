"""``python -m safeopt`` runs the command line."""

import sys

from safeopt.cli import main

sys.exit(main())
