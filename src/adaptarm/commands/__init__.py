"""Subcommands of the ``adaptarm`` command line, one module each (see :mod:`adaptarm.cli`)."""
