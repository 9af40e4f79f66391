"""The error of bad user input, ConfigError, apart from the checks that raise it.

config_base.py (and through it config.py) re-exports it; it lives here so that a module that only
names it (cost.py, the command line) loads no pydantic.
"""


class ConfigError(ValueError):
    """Bad user input in a config file or override; the message is one line naming file and key."""
