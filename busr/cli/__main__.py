"""``python -m busr.cli``: the same program as ``busr``."""

import sys

from busr.cli.main import main

sys.exit(main())
