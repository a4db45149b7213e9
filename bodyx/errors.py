"""The one base class of bad input, shared by the three commands.

`generate.errors.ConfigError` and `bodyx_eval.errors.BodyxError` both derive from
`InputError`, so `bodyx.cli.run_cli` maps either to exit code 2 with the message as the
whole line, whichever half raised it (a sweep raises both).
"""


class InputError(Exception):
    """Bad input (a file, a field, a value): the message names it and what was expected."""
