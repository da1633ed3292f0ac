"""The one exception hierarchy of kalnav.

Library code raises these; the command-line layer maps them to exit status 1 with a one-line
message. Messages say what failed and where: file, row and column, or the TOML key path.
"""


class KalnavError(Exception):
    """Base class of every error kalnav reports to a user."""


class ConfigError(KalnavError):
    """A configuration file, key or value is invalid (message names the file and key path)."""


class LogFormatError(KalnavError):
    """An input log cannot be used as it is (message names the file, row and column)."""


class OutputError(KalnavError):
    """An output folder cannot be written (exists and is not empty, or would overwrite inputs)."""


class ModelError(KalnavError):
    """A model was asked for something it cannot do (unknown sensor type, bad parameters)."""
