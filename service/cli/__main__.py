"""``python -m cablespan.service.cli``."""

from cablespan.service.cli import run

run()
