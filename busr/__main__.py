"""``python -m busr``: the ``busr`` command."""

import sys

from busr.cli.dispatch import main

if __name__ == "__main__":
    sys.exit(main())
