"""Exceptions for bad input, one type per kind of mistake. All subclass ``ValueError``, so the CLI
reports each in one line and ``except ValueError`` catches them all.

============================  ===============================================================
kind of mistake               exception
============================  ===============================================================
a parameter out of its range  :class:`ParameterError`: a field of a parameter record, an unknown
(or an unknown option)        option of one, a numeric argument (trials, durations, tolerances)
a log file                    :class:`LogError`: unreadable, truncated, corrupt, lacking fields
an output that exists         :class:`OutputExistsError` (without ``force``)
an estimator plugin           :class:`PluginError`; :class:`PluginWarning` for a broken one that
                              was installed, not asked for
anything else                 ``ValueError``: an unknown name (estimator, controller, dataset,
                              state), arrays of mismatched shapes
============================  ===============================================================
"""


class LogError(ValueError):
    """A log file is unreadable, truncated, corrupt, or lacks required channels or fields."""


class ParameterError(ValueError):
    """A parameter is outside its valid range; the message names it and the range."""


class OutputExistsError(ValueError):
    """An output exists and overwriting it was not asked for.

    The message tells a library caller to pass ``force=True``; :meth:`cli_message` tells a
    command-line user to add ``--force`` (the CLI prints that one).

    Parameters
    ----------
    existing : str
        What exists, e.g. ``"output out/x.mcap already exists"``.
    """

    def __init__(self, existing: str) -> None:
        self.existing = existing
        super().__init__(f"{existing}; pass force=True to overwrite")

    def cli_message(self) -> str:
        return f"{self.existing}; use --force to overwrite"


class PluginError(ValueError):
    """An estimator plugin cannot be loaded, or its estimator cannot be re-created in a worker."""


class PluginWarning(UserWarning):
    """An installed estimator plugin (entry point) failed to load; the other estimators still work."""
