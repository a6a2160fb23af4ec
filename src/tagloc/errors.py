"""Exceptions that the CLI reports as one line (exit 1) instead of a traceback."""


class TaglocError(Exception):
    """Base class: an error in the user's input or environment, not a bug.

    The message is always one line: line breaks that came in with file content (a camera name, a
    YAML key, a file name) are shown as ``\\n``.
    """

    def __str__(self) -> str:
        return "\\n".join(super().__str__().splitlines())


class ConfigError(TaglocError, ValueError):
    """A parameter, config file or YAML field is invalid."""


class FormatError(TaglocError, ValueError):
    """A data file (map, log, database, calibration) is malformed."""


class InputError(TaglocError, ValueError):
    """A measurement or pose handed to the library is invalid (NaN, wrong size, ...)."""
