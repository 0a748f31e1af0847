"""Errors that every package raises and the command line reports.

They live in the core, not in the CLI, so that the vehicle runtime, the twin and training raise
them without importing the command line.
"""

EXIT_INVALID_INPUT = 2


class InputError(ValueError):
    """Bad user input (file, field, frame). The CLI reports it in one line and exits with status 2."""
