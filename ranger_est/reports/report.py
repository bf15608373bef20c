"""What a benchmark report is: its settings and the finished report (the paper's reference values,
Tables 3 and 4, are :data:`ranger_est.sensors.gyro_noise.PAPER_TABLE3` and ``PAPER_TABLE4``).

:func:`ranger_est.reports.bench.bench` generates each standard dataset
(:mod:`ranger_est.reports.standard_datasets`) for a number of seeded trials, runs every
registered estimator on the raw frames, scores the estimates against the truth
(:mod:`ranger_est.reports.scoring`), draws :mod:`ranger_est.reports.figures` and returns a
:class:`Report`; :func:`ranger_est.reports.log_report.bench_log` does the same for one user log
(with truth: errors; without: noise, innovation statistics and agreement between estimators).
:func:`ranger_est.reports.render.write_report` writes ``report.md``, ``report.html``
(self-contained, figures as base64), ``results.json`` (every number in the tables) and the PNGs,
each atomically, never replacing a file without ``force``.

The same settings give the same bytes: nothing in the outputs depends on the clock or the
machine, except the throughput section, which is measured only with ``timing=True``.

Definitions (see ``docs/reports.md``):

* **start of integration**: the estimate's first finite tick after the frames' leading
  calibration ticks (:func:`metrics.integration_start_s`);
* **drift** |delta theta|, |delta phi| after T: |estimate - truth| at the first tick at least T
  after the start (Table 3 uses T = 10 s), per trial; the table gives mean and max over trials;
* **rate noise**: 60 % / 90 % quantiles of |rate error| pooled over the first
  :attr:`BenchSettings.noise_window_s` after the start of every trial (Table 4, measured "immediately
  after calibration" in the paper, Figures C-5, C-6);
* RMSE and max |error| over every tick after the start; NEES (4 states) for estimators with a
  covariance, with its chi-square band over the trials.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace

from ..errors import ParameterError

#: Estimators the library's issues call for; those not registered are listed as absent.
EXPECTED_ESTIMATORS = ("legacy", "complementary", "ekf")
#: Name of the paper's estimator, whose rows carry the paper's values beside them.
LEGACY = "legacy"

Progress = Callable[[Iterable, int, str], Iterator]


@dataclass(frozen=True)
class BenchSettings:
    """What :func:`bench` measures, and how much of it.

    Attributes
    ----------
    datasets : tuple of str
        Scenario names (:func:`ranger_est.datasets.scenarios.available`); empty means all.
    estimators : tuple of str
        Estimator names (:func:`ranger_est.fusion.available`); empty means all registered.
    trials : int
        Seeded trials per dataset; trial i uses seed ``seed + i``. Default 10 (assumption: the
        paper does not say over how many trials Table 3 averages; 10 keeps a full run in minutes).
    seed : int
        Seed of the first trial.
    seconds : float or None
        Length of each trial, s. None: the last drift mark plus :attr:`settle_s`.
    drift_marks_s : tuple of float
        Times after the start of integration at which drift is taken, s (Table 3: 10 s; the
        issue adds 60 s and 10 minutes).
    settle_s : float
        Extra length beyond the last mark, s (assumption: covers an estimator that starts
        integrating up to 2 s after the first frame).
    noise_window_s : float
        Window after the start of integration whose rate errors make Table 4, s (assumption:
        the paper's noise samples come from 10 s trials right after calibration).
    noise_fractions : tuple of float
        Table 4's fractions, 60 % and 90 %.
    closed_loop_trials, closed_loop_seconds : int, float
        Trials per estimator and controller, and the time after the release a trial must stay up
        to count as balanced, s (issue 7: 60 s; 10 trials keep a full report within minutes).
    closed_loop_controllers : tuple of str
        Controllers of the comparison (:func:`ranger_est.control.designs.available`): the
        paper's final LQR and the robust design by default; empty skips the closed loop.
    workers : int
        Processes for the closed-loop trials (1: in this process). The numbers do not depend on
        it (trials are seeded and put back in order).
    timing : bool
        Measure estimator throughput (wall clock: the only machine-dependent numbers).
    """

    datasets: tuple[str, ...] = ()
    estimators: tuple[str, ...] = ()
    trials: int = 10
    seed: int = 0
    seconds: float | None = None
    drift_marks_s: tuple[float, ...] = (10.0, 60.0, 600.0)
    settle_s: float = 2.0
    noise_window_s: float = 10.0
    noise_fractions: tuple[float, ...] = (0.6, 0.9)
    closed_loop_trials: int = 10
    closed_loop_seconds: float = 60.0
    closed_loop_controllers: tuple[str, ...] = ("lqr", "robust")
    workers: int = 1
    timing: bool = False

    def __post_init__(self) -> None:
        for name in ("trials", "seed", "closed_loop_trials", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ParameterError(f"BenchSettings.{name} must be an integer, got {value!r}")
        for name in ("drift_marks_s", "noise_fractions"):
            if not all(isinstance(v, numbers.Real) and math.isfinite(v) for v in getattr(self, name)):
                raise ParameterError(f"BenchSettings.{name} must be finite numbers, got {getattr(self, name)!r}")
        if self.trials < 1:
            raise ParameterError(f"BenchSettings.trials must be at least 1, got {self.trials}")
        if self.workers < 1:
            raise ParameterError(f"BenchSettings.workers must be at least 1, got {self.workers}")
        if self.seed < 0:
            raise ParameterError(f"BenchSettings.seed must be non-negative, got {self.seed}")
        if self.seconds is not None and not (0.0 < self.seconds < math.inf):
            raise ParameterError(f"BenchSettings.seconds must be a positive duration, got {self.seconds}")
        if not self.drift_marks_s or min(self.drift_marks_s) <= 0:
            raise ParameterError(f"BenchSettings.drift_marks_s must be positive times, got {self.drift_marks_s}")
        if tuple(self.noise_fractions) != tuple(sorted(self.noise_fractions)) or len(self.noise_fractions) != 2:
            raise ParameterError("BenchSettings.noise_fractions must be two increasing fractions (Table 4: 0.6, 0.9)")

    @property
    def trial_seconds(self) -> float:
        """Length of each trial, s."""
        return self.seconds if self.seconds is not None else max(self.drift_marks_s) + self.settle_s

    @classmethod
    def quick(cls, **changes) -> BenchSettings:
        """Settings for ``--quick`` (under a minute): 3 trials of 12 s; closed loop: the LQR, 2
        trials of 5 s."""
        base = cls(trials=3, seconds=12.0, closed_loop_trials=2, closed_loop_seconds=5.0,
                   closed_loop_controllers=("lqr",))
        return replace(base, **changes)


@dataclass(frozen=True)
class Report:
    """A finished report: the numbers, the document and the figures.

    Attributes
    ----------
    results : dict
        Every number in the tables, JSON-ready (``results.json``).
    blocks : list of tuple
        The document as blocks (``("h1", text)``, ``("p", text)``, ``("table", header, rows)``,
        ``("img", file name, caption)``), rendered by
        :func:`~ranger_est.reports.render.render_markdown` / :func:`~ranger_est.reports.render.render_html`.
    pngs : dict
        File name -> PNG bytes.
    """

    results: dict
    blocks: list
    pngs: dict[str, bytes] = field(default_factory=dict)

    @classmethod
    def assemble(cls, results: dict, blocks: list, pngs: dict[str, bytes]) -> Report:
        """A Report whose image blocks all name a drawn figure (PNGs sorted by file name)."""
        blocks = [b for b in blocks if b[0] != "img" or b[1] in pngs]
        return cls(results, blocks, dict(sorted(pngs.items())))
