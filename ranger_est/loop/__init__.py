"""The closed loop: plant, actuator, sensors, estimator and controller run one tick at a time,
and Monte Carlo studies of it on any executor. Above ``fusion``: it runs estimators through their
public interface (``step``, or the compiled step they publish with ``kernel()``), never their
private state.

Modules: :mod:`.config` (what a trial is), :mod:`.actuator` (the hip drive in the torque path),
:mod:`.plant` (per tick: integrate, truth record, sensors), :mod:`.engines` (:func:`run_trial`,
the Python engines), :mod:`.compiled` (the compiled engine), :mod:`.results` and :mod:`.spectra`
(a trial's outcome), :mod:`.monte_carlo` (studies). Rendering a comparison is
``ranger_est.reports.closed_loop``; a trial's MCAP log, ``ranger_est.datasets.closed_loop_log``.
"""

from .actuator import ActuatorParameters
from .config import ClosedLoopConfig, HandlingProcedure, ModelError, TrialSeeds
from .engines import ENGINES, run_trial
from .monte_carlo import Comparison, PairSummary, compare, run_study, run_variants, summarize
from .results import TrialResult, TrialSeries

__all__ = [
    "ENGINES",
    "ActuatorParameters",
    "ClosedLoopConfig",
    "Comparison",
    "HandlingProcedure",
    "ModelError",
    "PairSummary",
    "TrialResult",
    "TrialSeeds",
    "TrialSeries",
    "compare",
    "run_study",
    "run_trial",
    "run_variants",
    "summarize",
]
