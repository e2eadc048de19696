"""The busr command line: the dispatcher, every busr/ command's front end, argument checks and
figures.  Command modules are imported lazily by name (busr.cli.main.COMMAND_MODULE)."""
