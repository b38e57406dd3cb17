"""``python -m copd_twin.studies NAME [options]`` = ``copd-twin study NAME [options]``."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
