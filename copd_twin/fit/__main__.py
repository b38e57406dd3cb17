"""``python -m copd_twin.fit spirometry FILE ...`` (same as ``copd-twin fit ...``)."""

import sys

from .cli import main

sys.exit(main())
