"""`python -m calib.cli`: `h4` with the installed plugins."""

import sys

from calib.cli.dispatch import main

if __name__ == "__main__":
    sys.exit(main())
