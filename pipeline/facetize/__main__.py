"""``python -m facetize`` runs the command line."""

import sys

from facetize.cli import main

sys.exit(main())
