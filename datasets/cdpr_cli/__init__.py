"""cdpr_cli: the ``cdpr`` command line (one entry point, one module per command group)."""
