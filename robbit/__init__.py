"""The ``robbit`` command line: one module per command under ``robbit.commands``."""
