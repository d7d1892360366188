"""``python -m lmplace`` runs the CLI."""

from lmplace.cli import run

run()
