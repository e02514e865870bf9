"""``python -m facetize`` runs the command line."""

from facetize.cli import run

run()
