"""The generator's user-input error, in a module of its own so that the config (which
checks formats against the writers) and the writers (which refuse bad plugins) can both
raise it without importing each other."""
from bodyx.errors import InputError


class ConfigError(InputError, ValueError):
    """A bad preset, key, value or file: the message is the whole user-facing line."""
