"""Command lines (through ``main(argv)``) and library calls."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ranger_est.datasets import scenarios
from ranger_est.datasets.atomic import atomic_output
from ranger_est.datasets.dataset import read_dataset
from ranger_est.datasets.info import log_info
from ranger_est.datasets.log_reader import LogReader
from ranger_est.datasets.log_writer import LogWriter
from ranger_est.datasets.metadata import LogMetadata
from ranger_est.datasets.replay import replay
from ranger_est.reports.report import BenchSettings
from ranger_est.reports.standard_datasets import generate_dataset
from ranger_est.sensors import SensorSuite

from .common import (
    TICKS,
    Case,
    base_dataset,
    base_log,
    call_case,
    check,
    cli_case,
    custom_log,
    cut,
    frame_doc,
)


def cli_cases() -> list[Case]:
    log = ("in.mcap", base_log)
    cut_log = ("cut.mcap", lambda: cut(0.9))
    c = [
        cli_case("generate-seconds-1e9", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "1e9", "--out", "{d}/o.mcap"],
                 r"seconds must be a positive duration of at most 3600 s"),
        cli_case("generate-seconds-negative", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "-1", "--out", "{d}/o.mcap"],
                 r"seconds must be a positive duration"),
        cli_case("generate-seconds-nan", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "nan", "--out", "{d}/o.mcap"],
                 r"seconds must be a positive duration"),
        cli_case("generate-seconds-inf", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "inf", "--out", "{d}/o.mcap"],
                 r"seconds must be a positive duration"),
        cli_case("generate-seconds-word", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "ten", "--out", "{d}/o.mcap"],
                 r"argument --seconds: invalid float value: 'ten'"),
        cli_case("generate-seed-negative", ["dataset", "generate", "rest", "--seed", "-1", "--seconds", "1", "--out", "{d}/o.mcap"],
                 r"seed must be a non-negative integer"),
        cli_case("generate-seed-word", ["dataset", "generate", "rest", "--seed", "x", "--seconds", "1", "--out", "{d}/o.mcap"],
                 r"argument --seed: invalid int value"),
        cli_case("generate-unknown-scenario", ["dataset", "generate", "wobble", "--seed", "1", "--seconds", "1", "--out", "{d}/o.mcap"],
                 r"unknown scenario 'wobble'"),
        cli_case("generate-out-exists", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "0.01", "--out", "{d}/in.mcap"],
                 r"in\.mcap already exists; use --force", files=[log]),
        cli_case("generate-out-is-directory", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "0.01", "--out", "{d}"],
                 r"is a directory"),
        cli_case("info-missing-file", ["dataset", "info", "{d}/absent.mcap"], r"absent\.mcap: no such file"),
        cli_case("info-directory", ["dataset", "info", "{d}"], r"is a directory, not a log"),
        cli_case("info-truncated", ["dataset", "info", "{d}/cut.mcap"], r"truncated: .*use --salvage", files=[cut_log]),
        cli_case("info-truncated-salvage", ["dataset", "info", "{d}/cut.mcap", "--salvage", "--json"], None, files=[cut_log],
                 code=0),
        cli_case("info-max-record-bytes-0", ["dataset", "info", "{d}/in.mcap", "--max-record-bytes", "0"],
                 r"argument --max-record-bytes: '0' is not a positive number of bytes", files=[log]),
        cli_case("info-max-record-bytes-word", ["dataset", "info", "{d}/in.mcap", "--max-record-bytes", "lots"],
                 r"argument --max-record-bytes: 'lots' is not an integer", files=[log]),
        cli_case("info-max-record-bytes-too-small", ["dataset", "info", "{d}/in.mcap", "--max-record-bytes", "100"],
                 r"more than the limit of 100 \(raise it with --max-record-bytes", files=[log]),
        cli_case("info-gap-negative", ["dataset", "info", "{d}/in.mcap", "--gap-ms", "-5"], r"gap_ms", files=[log]),
        cli_case("replay-unknown-estimator", ["replay", "{d}/in.mcap", "--estimators", "kalman9", "--out", "{d}/o.mcap"],
                 r"unknown estimator\(s\) kalman9", files=[log]),
        cli_case("replay-no-estimator", ["replay", "{d}/in.mcap", "--estimators", ",", "--out", "{d}/o.mcap"],
                 r"no estimator named", files=[log]),
        cli_case("replay-gap-nan", ["replay", "{d}/in.mcap", "--estimators", "corpus_hold", "--out", "{d}/o.mcap", "--gap-ms", "nan"],
                 r"gap_ms must be a positive finite number", files=[log]),
        cli_case("replay-out-exists", ["replay", "{d}/in.mcap", "--estimators", "corpus_hold", "--out", "{d}/in.mcap"],
                 r"already exists; use --force", files=[log]),
        cli_case("replay-truth-without-truth", ["replay", "{d}/in.mcap", "--estimators", "truth", "--out", "{d}/o.mcap"],
                 r"needs truth records", files=[("in.mcap", lambda: custom_log([frame_doc(k) for k in range(3)]))]),
        cli_case("replay-truncated", ["replay", "{d}/cut.mcap", "--estimators", "corpus_hold", "--out", "{d}/o.mcap"],
                 r"truncated", files=[cut_log]),
        cli_case("replay-truncated-salvage", ["replay", "{d}/cut.mcap", "--estimators", "corpus_hold", "--out", "{d}/o.mcap",
                                               "--salvage", "--json"], None, files=[cut_log], code=0),
        cli_case("replay-not-mcap", ["replay", "{d}/in.mcap", "--estimators", "corpus_hold", "--out", "{d}/o.mcap"],
                 r"not an MCAP file", files=[("in.mcap", b"hello")]),
        cli_case("import-mcap-without-salvage", ["dataset", "import", "{d}/cut.mcap", "--format", "mcap", "--out", "{d}/o.mcap"],
                 r"needs --salvage", files=[cut_log]),
        cli_case("import-mcap-salvage-junk", ["dataset", "import", "{d}/j.mcap", "--format", "mcap", "--salvage", "--out",
                                              "{d}/o.mcap"], r"nothing to salvage", files=[("j.mcap", b"junk" * 100)]),
        cli_case("import-format-unknown", ["dataset", "import", "{d}/x", "--format", "parquet", "--out", "{d}/o.mcap"],
                 r"argument --format: invalid choice"),
        cli_case("import-csv-missing", ["dataset", "import", "{d}/absent.csv", "--format", "csv", "--out", "{d}/o.mcap"],
                 r"absent\.csv: no such file"),
        cli_case("import-daq-bad-line", ["dataset", "import", "{d}/t.txt", "--format", "ranger-daq", "--out", "{d}/o.mcap"],
                 r"t\.txt:1: expected 3 tab-separated fields", files=[("t.txt", "oops\n")]),
        cli_case("export-out-exists", ["dataset", "export", "{d}/in.mcap", "--format", "csv", "--out", "{d}/in.mcap"],
                 r"already exists; use --force", files=[log]),
        cli_case("export-truncated", ["dataset", "export", "{d}/cut.mcap", "--format", "csv", "--out", "{d}/o.csv"],
                 r"truncated", files=[cut_log]),
        cli_case("simulate-seconds-1e9", ["simulate", "--seconds", "1e9"], r"error: "),
        cli_case("simulate-theta0-nan", ["simulate", "--theta0", "nan"], r"x0 must be 4 finite numbers"),
        cli_case("sensors-noise-seconds-1e9", ["sensors", "noise", "--seconds", "1e9", "--trials", "1"], r"error: "),
        cli_case("analyze-r-word", ["analyze", "damping", "--R", "abc"], r"'abc' is not a number"),
        cli_case("unknown-command", ["fly"], r"invalid choice: 'fly'"),
        cli_case("bench-log-missing", ["bench", "--log", "{d}/absent.mcap", "--out", "{d}/b"], r"absent\.mcap: no such file"),
    ]
    return c


def library_cases() -> list[Case]:
    def log_path(d):
        path = d / "in.mcap"
        path.write_bytes(base_log())
        return path

    c = [
        call_case("replay-block-size-0", "library",
                  lambda d: replay(log_path(d), ["corpus_hold"], d / "o.mcap", block_size=0),
                  r"block_size must be a positive integer, got 0"),
        call_case("replay-block-size-fraction", "library",
                  lambda d: replay(log_path(d), ["corpus_hold"], d / "o.mcap", block_size=1.5),
                  r"block_size must be a positive integer, got 1.5"),
        call_case("replay-estimators-string", "library",
                  lambda d: replay(log_path(d), "corpus_hold", d / "o.mcap"),
                  r"estimators must be a non-empty list of names"),
        call_case("replay-estimators-empty", "library",
                  lambda d: replay(log_path(d), [], d / "o.mcap"), r"estimators must be a non-empty list"),
        call_case("replay-block-size-numpy", "library",
                  lambda d: replay(log_path(d), ["corpus_hold"], d / "o.mcap", block_size=np.int64(64)),
                  recovery=lambda r: check(r.ticks == TICKS), note="a numpy integer block size is fine"),
        call_case("generate-seed-numpy-int", "library", lambda d: scenarios.generate("rest", seed=np.int64(3), seconds=0.01),
                  recovery=lambda data: check(data.metadata.seed == 3 and type(data.metadata.seed) is int),
                  note="numpy integers are seeds"),
        call_case("generate-seed-bool", "library", lambda d: scenarios.generate("rest", seed=True, seconds=0.01),
                  r"seed must be a non-negative integer, got True"),
        call_case("generate-seed-fraction", "library", lambda d: scenarios.generate("rest", seed=1.5, seconds=0.01),
                  r"seed must be a non-negative integer, got 1.5"),
        call_case("generate-seed-negative", "library", lambda d: scenarios.generate("rest", seed=-2, seconds=0.01),
                  r"seed must be a non-negative integer, got -2"),
        call_case("generate-seconds-negative", "library", lambda d: scenarios.generate("rest", seed=1, seconds=-1),
                  r"seconds must be a positive duration"),
        call_case("generate-seconds-nan", "library", lambda d: scenarios.generate("rest", seed=1, seconds=math.nan),
                  r"seconds must be a positive duration"),
        call_case("generate-seconds-1e9", "library", lambda d: scenarios.generate("rest", seed=1, seconds=1e9),
                  r"at most 3600 s"),
        call_case("generate-seconds-string", "library", lambda d: scenarios.generate("rest", seed=1, seconds="5"),
                  r"seconds must be a positive duration.*'5'"),
        call_case("generate-name-number", "library", lambda d: scenarios.generate(5, seed=1, seconds=1.0),
                  r"unknown scenario 5"),
        call_case("generate-dataset-rest-standby-seconds-negative", "library",
                  lambda d: generate_dataset("rest-standby", seed=1, seconds=-1), r"seconds must be a positive duration"),
        call_case("bench-settings-trials-fraction", "library", lambda d: BenchSettings(trials=1.5),
                  r"BenchSettings.trials must be an integer, got 1.5"),
        call_case("bench-settings-trials-zero", "library", lambda d: BenchSettings(trials=0), r"trials must be at least 1"),
        call_case("bench-settings-drift-mark-nan", "library", lambda d: BenchSettings(drift_marks_s=(math.nan,)),
                  r"drift_marks_s must be finite numbers"),
        call_case("bench-settings-seed-negative", "library", lambda d: BenchSettings(seed=-1), r"seed must be non-negative"),
        call_case("bench-settings-workers-string", "library", lambda d: BenchSettings(workers="2"),
                  r"BenchSettings.workers must be an integer"),
        call_case("sensor-suite-string", "library", lambda d: SensorSuite("x"),
                  r"SensorSuite: params must be a SensorSuiteParameters, got 'x'"),
        call_case("log-writer-metadata-none", "library", lambda d: LogWriter(d / "o.mcap", None),
                  r"LogWriter: metadata must be a LogMetadata, got NoneType"),
        call_case("log-writer-70000-channels", "library",
                  lambda d: LogWriter(d / "o.mcap", LogMetadata(source="x"), extra_channels=[f"c{k}" for k in range(70000)]),
                  r"LogWriter: 70001 topics; an MCAP file holds at most 65535"),
        call_case("log-writer-t_ms-2e13", "library", _write_t_ms(20_000_000_000_000),
                  r"t_ms 20000000000000 is outside \+-18446744073709"),
        call_case("log-writer-t_ms-negative-2e13", "library", _write_t_ms(-20_000_000_000_000), r"t_ms -20000000000000 is outside"),
        call_case("log-reader-max-record-bytes-0", "library", lambda d: LogReader(log_path(d), max_record_bytes=0),
                  r"max_record_bytes must be a positive integer, got 0"),
        call_case("log-reader-max-record-bytes-string", "library", lambda d: LogReader(log_path(d), max_record_bytes="1"),
                  r"max_record_bytes must be a positive integer, got '1'"),
        call_case("log-reader-ticks-block-size-0", "library", lambda d: next(LogReader(log_path(d)).ticks(0)),
                  r"block_size must be a positive integer, got 0"),
        call_case("log-metadata-mode", "library", lambda d: LogMetadata(source="x", mode="run"), r"mode must be 'balance' or 'walking'"),
        call_case("read-dataset-directory", "library", lambda d: read_dataset(d), r"is a directory, not a log"),
        call_case("log-info-missing", "library", lambda d: log_info(d / "absent.mcap"), r"absent\.mcap: no such file"),
        call_case("stale-part-file-cleaned", "library", _stale_part_then_write,
                  recovery=lambda names: check(names == ["x.mcap"]), note="a dead writer's .part removed by the next write"),
        call_case("live-part-file-kept", "library", _live_part_kept,
                  recovery=lambda kept: check(kept), note="a part file a writer holds is not touched"),
        call_case("report-md-escapes-a-log-name", "library", _report_with_hostile_name,
                  recovery=lambda md: check("<img" not in md and "&lt;img" in md), note="HTML in a file name is escaped"),
    ]
    return c


def _write_t_ms(t_ms: int):
    def call(d):
        frames = base_dataset().frames[:3].copy()
        frames["t_ms"][1] = t_ms
        with LogWriter(d / "o.mcap", LogMetadata(source="x")) as w:
            w.write_ticks(frames)

    return call


def _stale_part_then_write(d: Path):
    import os

    part = d / ".x.mcap.abcdefgh.part"
    part.write_bytes(b"a killed writer's half log")
    os.utime(part, (1e9, 1e9))  # last written long ago, and nobody holds its lock
    with atomic_output(d / "x.mcap", force=False) as f:
        f.write(b"log")
    return sorted(os.listdir(d))


def _live_part_kept(d: Path):
    import os

    from ranger_est.datasets.atomic import remove_stale_parts

    with atomic_output(d / "x.mcap", force=False) as f:
        f.write(b"log")
        (part,) = [p for p in os.listdir(d) if p.endswith(".part")]
        os.utime(d / part, (1e9, 1e9))
        remove_stale_parts(d / "x.mcap")
        return part in os.listdir(d)


def _report_with_hostile_name(d: Path) -> str:
    from ranger_est.reports.render import render_markdown

    name = "a`<img src=x onerror=alert(1)>`b.mcap"
    return render_markdown([("h1", f"ranger_est: report on the log `{name}`")])


