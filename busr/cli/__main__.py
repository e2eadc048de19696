"""``python -m busr.cli``: the same program as ``busr``."""

import sys

from busr.cli.dispatch import main

if __name__ == "__main__":
    sys.exit(main())
