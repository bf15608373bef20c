"""Exceptions for bad input. They subclass ``ValueError`` so the CLI reports them in one line."""


class LogError(ValueError):
    """A log file is unreadable, truncated, corrupt, or lacks required channels or fields."""


class ParameterError(ValueError):
    """A parameter is outside its valid range; the message names it and the range."""
