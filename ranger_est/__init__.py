"""ranger_est: state estimation and sensor fusion for the Cornell Ranger.

The everyday API is here, loaded on first use (``import ranger_est`` imports no subpackage)::

    import ranger_est

    data = ranger_est.generate_dataset("rest-standby", seed=1, seconds=10.0)
    estimates = ranger_est.run_estimator("ekf", data)
    error = ranger_est.state_errors(estimates, data.truth)      # estimate - truth, (n, 6)
    ranger_est.metrics.rmse(error[:, 0])                        # theta, rad

=========================  ==============================================================
job                        names
=========================  ==============================================================
datasets and logs          :func:`generate_dataset`, :func:`available_datasets`,
                           :func:`read_dataset`, :func:`write_dataset`, :class:`Dataset`
estimators                 :func:`available_estimators`, :func:`create_estimator`,
                           :func:`run_estimator`, :func:`replay`, :func:`estimator_context`,
                           :class:`Estimator`, :class:`Estimate`, :class:`Estimates`,
                           :class:`EstimatorContext`
adding an estimator        :func:`register`, :func:`load_plugins`, :class:`PluginError`
                           (``docs/extending.md``)
closed loop, Monte Carlo   :class:`ClosedLoopConfig`, :func:`run_trial`, :func:`run_study`,
                           :func:`run_variants`, :func:`compare`, :func:`summarize`
metrics and reports        :mod:`metrics`, :func:`state_errors`, :func:`bench`,
                           :class:`BenchSettings`, :func:`write_report`
parameters                 :class:`RobotParameters`, :class:`SensorSuiteParameters`
=========================  ==============================================================

The packages follow the data flow, each importing only those before it:
:mod:`ranger_est.model` -> :mod:`~ranger_est.control` -> :mod:`~ranger_est.sim` (truth) ->
:mod:`~ranger_est.sensors` -> :mod:`~ranger_est.fusion` -> :mod:`~ranger_est.loop` ->
:mod:`~ranger_est.datasets` -> :mod:`~ranger_est.reports` -> :mod:`~ranger_est.cli`.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ranger_est")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

#: Public name -> (module, attribute in it; None: the module itself).
_EXPORTS: dict[str, tuple[str, str | None]] = {
    "Dataset": ("ranger_est.datasets.dataset", "Dataset"),
    "read_dataset": ("ranger_est.datasets.dataset", "read_dataset"),
    "write_dataset": ("ranger_est.datasets.dataset", "write_dataset"),
    "available_datasets": ("ranger_est.reports.standard_datasets", "available_datasets"),
    "generate_dataset": ("ranger_est.reports.standard_datasets", "generate_dataset"),
    "Estimate": ("ranger_est.fusion.base", "Estimate"),
    "Estimates": ("ranger_est.fusion.base", "Estimates"),
    "Estimator": ("ranger_est.fusion.base", "Estimator"),
    "EstimatorContext": ("ranger_est.fusion.base", "EstimatorContext"),
    "available_estimators": ("ranger_est.fusion.registry", "available"),
    "create_estimator": ("ranger_est.fusion.registry", "create"),
    "register": ("ranger_est.fusion.registry", "register"),
    "load_plugins": ("ranger_est.fusion.registry", "load_plugins"),
    "PluginError": ("ranger_est.errors", "PluginError"),
    "estimator_context": ("ranger_est.datasets.replay", "estimator_context"),
    "replay": ("ranger_est.datasets.replay", "replay"),
    "run_estimator": ("ranger_est.reports.scoring", "run_estimator"),
    "state_errors": ("ranger_est.reports.scoring", "state_errors"),
    "ClosedLoopConfig": ("ranger_est.loop", "ClosedLoopConfig"),
    "run_trial": ("ranger_est.loop", "run_trial"),
    "run_study": ("ranger_est.loop", "run_study"),
    "run_variants": ("ranger_est.loop", "run_variants"),
    "compare": ("ranger_est.loop", "compare"),
    "summarize": ("ranger_est.loop", "summarize"),
    "metrics": ("ranger_est.reports.metrics", None),
    "bench": ("ranger_est.reports.bench", "bench"),
    "BenchSettings": ("ranger_est.reports.report", "BenchSettings"),
    "write_report": ("ranger_est.reports.render", "write_report"),
    "RobotParameters": ("ranger_est.model.parameters", "RobotParameters"),
    "SensorSuiteParameters": ("ranger_est.sensors.parameters", "SensorSuiteParameters"),
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str):
    """Load a public name on first use (PEP 562) and keep it as a module attribute."""
    try:
        module, attribute = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'ranger_est' has no attribute {name!r}") from None
    value = import_module(module)
    if attribute is not None:
        value = getattr(value, attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
