"""A recorded closed-loop trial as an MCAP log (the ``balance --compare`` best trial)."""

from __future__ import annotations

from ..fusion.base import Estimate
from ..loop.config import ClosedLoopConfig, TrialSeeds
from ..loop.results import TrialResult
from .mcap_log import LogWriter
from .metadata import LogMetadata


def write_trial_log(path, result: TrialResult, config: ClosedLoopConfig, seed: int, *,
                    force: bool = False) -> None:
    """One recorded trial as an MCAP log: frames, truth and the estimates the controller used."""
    s = result.series
    metadata = LogMetadata(
        source="scenario", scenario="balance-closed-loop", seed=seed,
        seconds=len(s.truth) * config.dt_s, mode="balance", tick_period_ms=1000.0 * config.dt_s,
        robot=config.trial_plant(TrialSeeds.draw(seed, result.trial, config.procedure)),
        sensors=config.sensors, nominal_robot=config.nominal_plant,
        scenario_parameters={"estimator": result.estimator, "controller": result.controller,
                             "trial": result.trial, "config": config},
    )
    with LogWriter(path, metadata, truth=True, estimators=[result.estimator], force=force) as log:
        block = 4096
        for start in range(0, len(s.frames), block):
            log.write_ticks(s.frames[start:start + block], s.truth[start:start + block])
        for record in s.estimates:
            log.write_estimate(result.estimator, Estimate(record))
