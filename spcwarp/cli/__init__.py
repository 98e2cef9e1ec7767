"""Command-line interface: ``spcwarp`` and its sub-commands, one module per command group."""
