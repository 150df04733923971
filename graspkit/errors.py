"""The one exception type that CLIs turn into a one-line message (no traceback)."""


class UserError(Exception):
    """Bad input from a user: the message says what is wrong and how to fix it, on one line."""
