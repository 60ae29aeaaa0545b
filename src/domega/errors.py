"""User-facing errors and warnings.

A :class:`DomegaError` is a mistake in the user's input (a file, an argument); the CLI prints its
message on one line and exits with status 2. Invariants use ``assert``; they are bugs, not input
errors.
"""


class DomegaError(ValueError):
    """Bad user input: the message names the file or argument and what to do."""


class DomegaWarning(UserWarning):
    """Something in the input was changed by a named policy (e.g. negative pixels clamped)."""
