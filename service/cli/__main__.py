"""``python -m cablespan.service.cli``."""

import sys

from cablespan.service.cli import main

sys.exit(main())
