"""The one exception type for bad input: its message is the whole user-facing line."""


class BodyxError(Exception):
    """Bad input (file, field, value): the message names it and what was expected."""
