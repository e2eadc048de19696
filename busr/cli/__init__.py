"""The busr command line: the dispatcher, every busr/ command's front end, argument checks and
figures.  Command modules are imported lazily by name (busr.cli.dispatch.COMMAND_MODULE).

``main`` is the console script's entry point (``busr = busr.cli:main``)."""

from busr.cli.dispatch import main

__all__ = ["main"]
