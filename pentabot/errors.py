"""The project's error types: every user-facing failure is a PentabotError with a message
that says what was wrong and what to do. The CLI prints it without a traceback."""


class PentabotError(Exception):
    """Base class of all errors the CLI reports to the user as `error: <message>`."""


class ConfigError(PentabotError):
    """A config or scenario file is missing, malformed, or has a bad key or value."""


class UsageError(PentabotError):
    """The command line or an input file is wrong in a way the user can fix."""
