"""Offline replay: run registered estimators over a log, streaming, and score them against truth.

Frames are read block by block (:meth:`LogReader.ticks`), checked by the bad-input policy of
:mod:`.quality`, and fed to each estimator one ``step`` at a time, exactly as in the closed
loop. Estimates go to ``/ranger/estimate/NAME`` of the output log and, when the input has truth,
estimate minus truth to ``/ranger/error/NAME``. Memory is constant in the log length.

Scores per estimator against truth: :mod:`.error_score`; consistency without truth:
:mod:`.consistency`.

With ``smooth``, each named estimator that records its transitions is also RTS-smoothed over the
whole log (:mod:`.smoothed_replay`): ``/ranger/estimate/NAME-smoothed`` (and its errors) are
written after the forward pass and scored under the name ``NAME-smoothed``.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from .. import __version__
from ..errors import LogError, ParameterError
from ..fusion import registry
from ..fusion.base import ESTIMATE_FIELDS, INNOVATION_DTYPE, EstimatorContext
from ..model.parameters import RobotParameters
from ..model.truth_record import model_state
from ..sensors.parameters import SensorSuiteParameters
from .calibration_file import CalibrationFile, calibrated_context
from .codec import codec
from .consistency import ConsistencyScore, outside_hold
from .error_score import SCORE_NAMES, ErrorScore
from .log_reader import LogReader
from .log_writer import LogWriter, estimate_values
from .metadata import LogMetadata
from .plausibility import log_profile
from .quality import InputMonitor, InputPolicy
from .record_scan import DEFAULT_MAX_RECORD_BYTES
from .smoothed_replay import TRUTH_COLUMNS, SmoothedTopic
from .sparse import ReadingIntervals, RobotEstimates, sparsity
from .topics import FRAMES_TOPIC, error_topic, estimate_topic

_FIELD_INDEX = {name: i for i, (name, _, _) in enumerate(ESTIMATE_FIELDS)}
_STATE_INDEX = [_FIELD_INDEX[n] for n in ("theta", "theta_dot", "phi", "phi_dot")]
_ANGLE_INDEX = [_FIELD_INDEX["stance_leg_angle"], _FIELD_INDEX["swing_leg_angle"]]
_MISSING_INDEX = _FIELD_INDEX["input_missing"]

#: Name of the metadata record holding the replay's counts and scores in the output log.
REPLAY_RECORD = "ranger_est.replay"


@dataclass
class ReplayResult:
    """Outcome of :func:`replay`.

    Attributes
    ----------
    ticks : int
        Frames passed to the estimators (after the bad-input policy dropped any).
    scores : dict
        Per estimator, the scores of :data:`SCORE_NAMES` (None where not measurable).
    input : dict
        The bad-input counts (:meth:`InputMonitor.summary`).
    estimates : dict
        Per estimator: estimates written, ticks without an estimate (oracle without truth),
        ticks with a non-finite state estimate.
    salvage : dict or None
        The salvage report, when the log was read with ``salvage``.
    sparse : dict
        Per estimator, :func:`~ranger_est.datasets.sparse.sparsity` of the log.
    log_shows : dict or None
        When the log is too sparse for some estimator, what it does show: ``contacts``
        (per leg pair and ``steps``) and ``robot_estimates`` (the ``EST_*`` channels).
    consistency : dict
        Per estimator, :meth:`~ranger_est.datasets.consistency.ConsistencyScore.summary`: NIS
        against its chi-square band, innovation whiteness per row, gating, NEES where the log
        has truth, and flags.
    """

    ticks: int
    scores: dict[str, dict[str, float | None]]
    input: dict
    estimates: dict[str, dict[str, int]] = field(default_factory=dict)
    salvage: dict | None = None
    sparse: dict[str, dict] = field(default_factory=dict)
    log_shows: dict | None = None
    consistency: dict[str, dict] = field(default_factory=dict)
    calibration: dict | None = None

    @property
    def too_sparse(self) -> dict[str, str]:
        """Name -> reason, for the estimators the log is too sparse for."""
        return {n: v["reason"] for n, v in self.sparse.items() if v["too_sparse"]}

    def as_json(self) -> dict:
        """The ``--json`` document: ``{"ticks": N, "estimators": {NAME: {scores}}, "consistency":
        {NAME: {...}}}`` (:class:`~.consistency.ConsistencyScore`: ``nis_in_band_fraction``,
        ``nees_in_band_fraction``, whiteness, gating, flags), plus ``too_sparse`` (name ->
        reason) and ``log_shows`` when the log is too sparse for an estimator, and ``time_gaps``
        (count, longest, threshold, ms) when the clock jumped: the first frame after a gap is
        flagged ``input_missing`` in every estimate, and the EKF restarts its motion states after
        one longer than its ``max_gap_s`` (``reset_applied``)."""
        doc = {"ticks": self.ticks, "estimators": {n: dict(s) for n, s in self.scores.items()},
               "consistency": self.consistency}
        if self.input.get("gaps"):
            doc["time_gaps"] = {"count": self.input["gaps"], "max_gap_ms": self.input["max_gap_ms"],
                                "threshold_ms": self.input["gap_threshold_ms"]}
        if self.too_sparse:
            doc["too_sparse"] = self.too_sparse
            doc["log_shows"] = self.log_shows
        if self.calibration is not None:
            doc["calibration"] = self.calibration
        return doc

    def as_record(self) -> dict:
        """Everything, for the ``ranger_est.replay`` metadata record of the output log."""
        return {
            "ticks": self.ticks,
            "scores": self.scores,
            "input": self.input,
            "estimates": self.estimates,
            "salvage": self.salvage,
            "consistency": self.consistency,
            "calibration": self.calibration,
            **({"sparse": self.sparse, "log_shows": self.log_shows} if self.too_sparse else {}),
        }


def estimator_context(metadata: LogMetadata | None, options: dict | None = None) -> EstimatorContext:
    """The context an estimator gets for a log: the nominal parameters the log recorded.

    Nominal robot/sensor parameters are used when recorded, else those of the hardware profile
    the log declares (``notes.hardware``), else the true ones the log was made with, else the
    defaults (paper Table 1; the sensor suite's defaults). Estimators read only
    ``sensors.nominal`` (the sensor package's contract), so passing the true record is safe.
    """
    meta = metadata or LogMetadata(source="unknown")
    profile, declared = log_profile(meta)
    robot = meta.nominal_robot or (profile.robot if declared else None) or meta.robot or RobotParameters()
    sensors = (meta.nominal_sensors or (profile.sensors if declared else None) or meta.sensors
               or SensorSuiteParameters())
    return EstimatorContext(robot=robot, sensors=sensors, mode=meta.mode, options=dict(options or {}),
                            hardware=profile.name)


def replay(
    log: str | os.PathLike,
    estimators: list[str],
    out: str | os.PathLike,
    *,
    force: bool = False,
    salvage: bool = False,
    policy: InputPolicy | None = None,
    options: dict | None = None,
    progress: Callable[[Iterable, int, str], Iterator] | None = None,
    block_size: int = 256,
    max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES,
    smooth: bool = False,
    calibration: CalibrationFile | None = None,
) -> ReplayResult:
    """Replay a log through registered estimators and write their estimates and errors to ``out``.

    Parameters
    ----------
    log : path-like
        Input MCAP log with ``/ranger/frames`` (and optionally ``/ranger/truth``).
    estimators : list of str
        Registered estimator names (:func:`ranger_est.fusion.available`).
    out : path-like
        Output MCAP path; written atomically, never replacing a file unless ``force``.
    force : bool
        Replace an existing ``out``.
    salvage : bool
        Read a damaged log by skipping its damaged chunks.
    policy : InputPolicy
        Bad-input thresholds (default :class:`InputPolicy`).
    options : dict
        Passed to every estimator factory in ``EstimatorContext.options``.
    progress : callable
        ``progress(blocks, total, label)`` wrapper for a progress bar (``cli.common.progress``).
    block_size : int
        Frames decoded at a time.
    max_record_bytes : int
        Largest record the reader loads (:class:`~ranger_est.datasets.log_reader.LogReader`).
    smooth : bool
        Also write and score each estimator's fixed-interval smoothing (module docstring); an
        estimator that records no transitions is a :class:`ParameterError`.
    calibration : CalibrationFile, optional
        Start the estimators from this calibration (:func:`.calibration_file.calibrated_context`);
        the result records which (``calibration``: file and SHA-256).

    Returns
    -------
    ReplayResult
    """
    if isinstance(estimators, str) or not estimators:
        raise ParameterError(f"estimators must be a non-empty list of names, got {estimators!r}")
    if isinstance(block_size, bool) or not isinstance(block_size, numbers.Integral) or block_size < 1:
        raise ParameterError(f"block_size must be a positive integer, got {block_size!r}")
    reader = LogReader(log, salvage=salvage, max_record_bytes=max_record_bytes)
    reader.require(FRAMES_TOPIC)
    context = calibrated_context(estimator_context(reader.metadata, options), calibration)
    models = {name: registry.create(name, context) for name in estimators}
    has_truth = reader.has_truth
    for name, model in models.items():
        if getattr(model, "needs_truth", False) and not has_truth:
            raise LogError(f"the {name!r} estimator needs truth records; {reader.path} has none")
        model.reset()
    smoothing: dict[str, SmoothedTopic] = {}
    try:
        for name, model in models.items() if smooth else ():
            smoothing[name] = SmoothedTopic(name, model)
        return _replay(reader, log, estimators, out, models, smoothing, context, force, salvage, policy,
                       progress, block_size, None if calibration is None else calibration.provenance())
    finally:
        for topic in smoothing.values():
            topic.discard()


def _replay(reader, log, estimators, out, models, smoothing, context, force, salvage, policy, progress,
            block_size, calibration) -> ReplayResult:
    has_truth = reader.has_truth
    written = list(estimators) + [t.smoothed for t in smoothing.values()]
    in_meta = reader.metadata or LogMetadata(source="unknown")
    out_meta = replace(
        in_meta,
        source="replay",
        library_version=__version__,
        notes={
            **in_meta.notes,
            "input_log": os.fspath(log),
            "original_source": in_meta.source,
            "estimators": list(estimators),
            **({"smoothed": [t.smoothed for t in smoothing.values()]} if smoothing else {}),
            "gap_ms": (policy or InputPolicy()).gap_ms,
            **({"calibration": calibration} if calibration is not None else {}),
        },
    )
    monitor = InputMonitor(policy)
    intervals = ReadingIntervals(_contact_threshold(context))
    scores = {name: ErrorScore() for name in written}
    consistency = {name: ConsistencyScore() for name in written}
    counts = {name: {"written": 0, "skipped_no_truth": 0} for name in written}
    total_blocks = _expected_blocks(reader, block_size)
    with LogWriter(
        out,
        out_meta,
        frames=False,
        estimators=written,
        errors=written if has_truth else [],
        force=force,
    ) as writer:
        channels = {
            name: (writer.channel(estimate_topic(name)), writer.channel(error_topic(name)) if has_truth else None)
            for name in written
        }
        blocks = reader.ticks(block_size)
        if progress is not None:
            blocks = progress(blocks, total_blocks, "replay")
        t0_ms = None
        for block in blocks:
            verdict = monitor.check(block.frames)
            intervals.add(verdict.frames[verdict.accept])
            if t0_ms is None and len(block.frames):
                t0_ms = int(block.frames["t_ms"][0])
            _run_block(block, verdict, t0_ms, models, channels, writer, scores, counts, smoothing, consistency)
        for topic in smoothing.values():
            est_ch, err_ch = channels[topic.smoothed]
            counts[topic.smoothed]["written"] = topic.finish(writer, est_ch, err_ch, scores[topic.smoothed],
                                                             consistency[topic.smoothed])
            counts[topic.smoothed]["prior_not_positive_definite"] = topic.prior_not_positive_definite
        for name in written:
            counts[name]["nonfinite_state"] = scores[name].nonfinite_estimates
        sparse = sparsity(models, intervals, context.robot)
        log_shows = None
        if any(v["too_sparse"] for v in sparse.values()):
            log_shows = {"contacts": intervals.contacts(), "robot_estimates": robot_estimates(reader)}
        result = ReplayResult(
            ticks=monitor.accepted,
            scores={
                name: scores[name].scores() if has_truth else dict.fromkeys(SCORE_NAMES)
                for name in written
            },
            input=monitor.summary(),
            estimates=counts,
            consistency={name: consistency[name].summary() for name in written},
            salvage=reader.salvage_report.as_dict() if salvage else None,
            sparse=sparse,
            log_shows=log_shows,
            calibration=calibration,
        )
        writer.add_record(REPLAY_RECORD, result.as_record())
    return result


def _contact_threshold(context: EstimatorContext) -> float:
    """The nominal contact threshold of the context's sensors (sensor units)."""
    sensors = context.sensors
    nominal = getattr(sensors, "nominal", sensors)
    return float(nominal.contact.threshold_raw)


def robot_estimates(reader: LogReader) -> dict[str, dict]:
    """:class:`~ranger_est.datasets.sparse.RobotEstimates` of a log's ``EST_*`` extra channels
    (one more pass over the file, only when it has such channels)."""
    summary = RobotEstimates()
    if not any(RobotEstimates.wants(t) for t in reader.topics):
        return {}
    extra_codec = codec("extra")
    for channel, message, _ in reader.messages():
        if RobotEstimates.wants(channel.topic):
            row = extra_codec.decode([message.data], f"{reader.path}: {channel.topic}")[0]
            summary.add(channel.topic, int(row["t_ms"]), float(row["value"]))
    return summary.summary()


def _expected_blocks(reader: LogReader, block_size: int) -> int:
    """Blocks the progress bar expects (0 when the log has no statistics record)."""
    n = reader.expected_messages(FRAMES_TOPIC) or 0
    return -(-n // block_size)


def _estimate_rows(model, frames, truth, ticks: np.ndarray) -> tuple[list[tuple], np.ndarray | None]:
    """Logged field values of the estimates for the given ticks of a block, and their
    innovations (None when the estimator reports none).

    A ``stateless`` estimator is run on the block at once (equal to the step loop by its
    declaration); any other is stepped tick by tick.
    """
    needs_truth = getattr(model, "needs_truth", False)
    if getattr(model, "stateless", False):
        estimates = model.run(frames[ticks], truth[ticks]) if needs_truth else model.run(frames[ticks])
        rows = estimates.records.tolist()
        n = len(rows)
        upper = ([_NO_COVARIANCE] * n if estimates.covariance is None
                 else [tuple(c) for c in estimates.covariance[:, _UPPER[0], _UPPER[1]].tolist()])
        innov = [_NO_INNOVATIONS] * n if estimates.innovations is None else estimates.innovations.tolist()
        return [r + c + v for r, c, v in zip(rows, upper, innov, strict=True)], estimates.innovations
    step = model.step
    if needs_truth:
        steps = [step(frames[i], truth[i]) for i in ticks.tolist()]
    else:
        steps = [step(frames[i]) for i in ticks.tolist()]
    innovations = None
    if steps[0].innovation is not None:
        innovations = np.array([e.innovation for e in steps], dtype=INNOVATION_DTYPE)
    return [estimate_values(e) for e in steps], innovations


_NO_COVARIANCE = (math.nan,) * 10
_NO_INNOVATIONS = (math.nan,) * len(INNOVATION_DTYPE.names)
_UPPER = np.triu_indices(4)
_COVARIANCE_START = len(ESTIMATE_FIELDS)
_GATED_INDEX = _FIELD_INDEX["gated"]


def _covariances(values: np.ndarray) -> np.ndarray:
    """The 4 x 4 covariances of logged rows (``values``: rows as floats, the upper triangle
    after the record's fields)."""
    P = np.empty((len(values), 4, 4))
    upper = values[:, _COVARIANCE_START:_COVARIANCE_START + 10]
    P[:, _UPPER[0], _UPPER[1]] = upper
    P[:, _UPPER[1], _UPPER[0]] = upper
    return P


def _truth_columns(ticks, with_truth, x_true, angles_true, elapsed_s, counted) -> np.ndarray:
    """The smoothing spool's truth columns (:data:`.smoothed_replay.TRUTH_COLUMNS`) of ``ticks``."""
    columns = np.full((len(ticks), TRUTH_COLUMNS), np.nan)
    columns[:, 0] = 0.0
    columns[:, 7] = elapsed_s
    columns[:, 8] = counted
    if x_true is not None:
        columns[:, 0] = with_truth
        columns[:, 1:5] = x_true[ticks]
        columns[:, 5:7] = angles_true[ticks]
    return columns


def _run_block(block, verdict, t0_ms, models, channels, writer, scores, counts, smoothing, consistency) -> None:
    frames = verdict.frames
    accepted = np.flatnonzero(verdict.accept)
    if len(accepted) == 0:
        return
    t_ms = frames["t_ms"]
    truth = block.truth
    x_true = angles_true = None
    if truth is not None:
        x_true = model_state(truth)
        inner = truth["stance"] == 1
        angles_true = np.stack(
            [
                np.where(inner, truth["theta_inner"], truth["theta_outer"]),
                np.where(inner, truth["theta_outer"], truth["theta_inner"]),
            ],
            axis=-1,
        )
    estimate_codec, error_codec = codec("estimate"), codec("error")
    add = writer.add
    for name, model in models.items():
        est_ch, err_ch = channels[name]
        ticks = accepted
        if getattr(model, "needs_truth", False):
            ticks = accepted[block.truth_ok[accepted]]
            counts[name]["skipped_no_truth"] += len(accepted) - len(ticks)
        if len(ticks) == 0:
            continue
        rows, innovations = _estimate_rows(model, frames, truth, ticks)
        flag = verdict.input_missing[ticks].tolist()
        rows = [
            r[:_MISSING_INDEX] + (1,) + r[_MISSING_INDEX + 1 :] if f and not r[_MISSING_INDEX] else r
            for r, f in zip(rows, flag, strict=True)
        ]
        tick_ms = t_ms[ticks].tolist()
        for t, payload in zip(tick_ms, estimate_codec.encode_rows(rows), strict=True):
            add(est_ch, t, payload)
        counts[name]["written"] += len(rows)
        if name in smoothing:
            with_truth = block.truth_ok[ticks] if truth is not None else None
            smoothing[name].add(rows, _truth_columns(ticks, with_truth, x_true, angles_true,
                                                     (t_ms[ticks] - t0_ms) / 1000.0,
                                                     outside_hold(frames["robot_mode"][ticks])))
        all_values = np.array(rows, dtype=float)
        gated = all_values[:, _GATED_INDEX]
        if truth is None:
            consistency[name].add_block(gated, innovations)
            continue
        with_truth = block.truth_ok[ticks]
        values = all_values[with_truth]
        scored = ticks[with_truth]
        err = values[:, _STATE_INDEX] - x_true[scored]
        counted = outside_hold(frames["robot_mode"][scored])
        consistency[name].add_block(gated, innovations, err[counted], _covariances(values[counted]))
        angle_err = values[:, _ANGLE_INDEX] - angles_true[scored]
        err_rows = [
            (t,) + tuple(e)
            for t, e in zip(t_ms[scored].tolist(), np.hstack([err, angle_err]).tolist(), strict=True)
        ]
        for row, payload in zip(err_rows, error_codec.encode_rows(err_rows), strict=True):
            add(err_ch, row[0], payload)
        scores[name].add_block(err, (t_ms[scored] - t0_ms) / 1000.0)
