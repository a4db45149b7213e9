"""The evaluator's bad-input error: its message is the whole user-facing line."""
from bodyx.errors import InputError


class BodyxError(InputError):
    """Bad input (file, field, value): the message names it and what was expected."""
