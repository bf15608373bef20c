"""``ranger-est dataset list|generate|info|import|export``: scenario datasets and log files."""

from __future__ import annotations

import argparse

from ..datasets import csv_log, scenarios, topic_csv
from ..datasets.atomic import check_output
from ..datasets.dataset import write_dataset
from ..datasets.info import log_info
from ..datasets.log_reader import LogReader
from ..datasets.overrides import parse_assignments
from ..datasets.quality import InputPolicy
from ..datasets.ranger_daq import DEFAULT_HARDWARE, import_daq
from ..datasets.salvage import salvage_log
from ..datasets.topics import FRAMES_TOPIC
from ..sensors.profiles import PROFILES
from .common import add_max_record_bytes, human_number, print_json


def register(subparsers) -> None:
    """Add the ``dataset`` command and its subcommands."""
    parser = subparsers.add_parser(
        "dataset", help="generate scenario datasets; inspect, import and export logs"
    )
    sub = parser.add_subparsers(dest="dataset_command", metavar="SUBCOMMAND", required=True)

    p = sub.add_parser("list", help="the registered scenarios")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(handler=_list)

    p = sub.add_parser("generate", help="generate a scenario into an MCAP log")
    p.add_argument("name", help="scenario name (see: ranger-est dataset list)")
    p.add_argument("--seed", type=int, required=True, help="generator seed")
    p.add_argument("--seconds", type=float, required=True, help="duration, s")
    p.add_argument("--out", required=True, help="output .mcap")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", dest="overrides",
                   help="override a robot or sensor parameter (repeatable): robot.FIELD (the simulated "
                        "robot), nominal_robot.FIELD (the model the log gives estimators; default: the "
                        "robot), sensors.nominal.*/sensors.hardware.* (e.g. robot.m_b=2.6, "
                        "sensors.hardware.gyro_outer.noise_density_rad_s_rthz=0.001)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(handler=_generate)

    p = sub.add_parser("info", help="channels, counts, time range, truth, bad input of a log")
    p.add_argument("file", help="an .mcap log")
    p.add_argument("--salvage", action="store_true", help="read past damaged chunks, count losses")
    add_max_record_bytes(p)
    p.add_argument("--gap-ms", type=float, default=None, help="gap threshold, ms (default 20)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(handler=_info)

    p = sub.add_parser("import", help="convert CSV / lab telemetry text (or salvage an MCAP)")
    p.add_argument("file", help="input file")
    p.add_argument(
        "--format",
        required=True,
        choices=("csv", "ranger-daq", "mcap"),
        help="csv, ranger-daq (lab telemetry text), or mcap (with --salvage: a clean copy)",
    )
    p.add_argument("--channel-table", metavar="CSV",
                   help="the lab's channel table naming the ids (ranger-daq only; default: the "
                        "file's own ID_ table, else the built-in ids of the 2015 firmware)")
    p.add_argument("--hardware", metavar="PROFILE", default=None,
                   help="hardware profile of the robot that wrote the log (ranger-daq only): "
                        + ", ".join(f"{n} ({prof.summary})" for n, prof in PROFILES.items())
                        + f"; default {DEFAULT_HARDWARE}")
    p.add_argument("--out", required=True, help="output .mcap")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--salvage", action="store_true", help="mcap: recover every intact chunk")
    add_max_record_bytes(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(handler=_import)

    p = sub.add_parser("example", help="write an example input: lab telemetry text, or a damaged MCAP")
    p.add_argument("kind", choices=("telemetry", "damaged"),
                   help="telemetry: a simulated walk as the lab's DAQ text log (import with "
                        "--format ranger-daq); damaged: a balance log cut short (import with "
                        "--format mcap --salvage)")
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--seed", type=int, default=1, help="scenario seed (default 1)")
    p.add_argument("--seconds", type=float, default=10.0, help="scenario duration, s (default 10)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(handler=_example)

    p = sub.add_parser("export", help="write a log's frames and truth, estimates and errors as CSV")
    p.add_argument("file", help="an .mcap log")
    p.add_argument("--format", required=True, choices=("csv",), help="output format")
    p.add_argument("--out", help="output path of the frames CSV (default: FILE with the .csv suffix); "
                                 "other topics go beside it as OUT-STEM.estimate.NAME.csv etc.")
    p.add_argument("--topics", help="comma-separated topics to write (default: the frames, if any, and "
                                    "every estimate and error topic)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--salvage", action="store_true", help="read past damaged chunks")
    add_max_record_bytes(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(handler=_export)


def _list(args: argparse.Namespace) -> int:
    table = scenarios.available()
    if args.json:
        print_json({"scenarios": [{"name": n, "summary": s} for n, s in table.items()]})
    else:
        for name, summary in table.items():
            print(f"{name:<22} {summary}")
    return 0


def _generate(args: argparse.Namespace) -> int:
    overrides = parse_assignments(args.overrides)
    dataset = scenarios.generate(args.name, seed=args.seed, seconds=args.seconds, overrides=overrides)
    write_dataset(args.out, dataset, force=args.force)
    t = dataset.frames["t_ms"]
    doc = {
        "scenario": args.name,
        "seed": args.seed,
        "seconds": args.seconds,
        "ticks": len(dataset),
        "time_range_ms": [int(t[0]), int(t[-1])] if len(t) else None,
        "parameter_overrides": dataset.metadata.notes.get("parameter_overrides", {}),
        "out": args.out,
    }
    if args.json:
        print_json(doc)
    else:
        changed = "".join(f", {k} = {human_number(v) if isinstance(v, float) else v}"
                          for k, v in doc["parameter_overrides"].items())
        print(f"wrote {args.out}: scenario {args.name}, seed {args.seed}, {len(dataset)} ticks{changed}")
    return 0


def _info(args: argparse.Namespace) -> int:
    policy = InputPolicy() if args.gap_ms is None else InputPolicy(gap_ms=args.gap_ms)
    doc = log_info(args.file, salvage=args.salvage, policy=policy, max_record_bytes=args.max_record_bytes)
    if args.json:
        print_json(doc)
        return 0
    print(f"{doc['path']}: schema v{doc['schema_version']}, written by ranger_est {doc['library_version']}")
    meta = doc["metadata"]
    if meta:
        made = f"{meta['source']}" + (f" {meta['scenario']} seed {meta['seed']}" if meta["scenario"] else "")
        print(f"made by: {made}")
    print(f"truth: {'yes' if doc['truth'] else 'no'}")
    print("channels:")
    for c in doc["channels"]:
        print(f"  {c['topic']:<34} {c['messages']:>9} messages  {c['schema']}")
    frames = doc["frames"]
    if frames:
        span = frames["time_range_ms"]
        print(f"frames: {frames['count']}, t = {human_number(span[0] if span else None)} .. "
              f"{human_number(span[1] if span else None)} ms, tick {human_number(frames['tick_period_ms'])} ms")
        longest = f" (longest {human_number(frames['max_gap_ms'])} ms)" if frames["gaps"] else ""
        print(f"  duplicate timestamps {frames['duplicate_timestamps']}, out of order "
              f"{frames['out_of_order_timestamps']}, gaps > {frames['gap_threshold_ms']:g} ms "
              f"{frames['gaps']}{longest}")
        print(f"  NaN readings {sum(frames['nan_readings'].values())}, infinite readings "
              f"{sum(frames['inf_readings'].values())}; never present: "
              f"{', '.join(frames['empty_fields']) or 'none'}")
        hw = doc["hardware"]
        implausible = frames["implausible_readings"]
        print(f"  hardware {hw['profile']}" + ("" if hw["declared"] else " (not declared: the default)")
              + f"; implausible readings: {'none' if not implausible else f'{len(implausible)} field(s)'}")
        for name, c in implausible.items():
            lo, hi = c["plausible"]
            print(f"    {name:<26} {c['count']:>7}  in {c['min']:.4g} .. {c['max']:.4g} {c['unit']} "
                  f"(plausible {lo:.4g} .. {hi:.4g})")
    if doc["salvage"]:
        _print_salvage(doc["salvage"])
    return 0


def _print_salvage(report: dict) -> None:
    lost = report["messages_lost"]
    lost_text = "unknown" if lost is None else (str(lost) if report["lost_exact"] else f"about {lost}")
    if report.get("frames_lost") is not None:
        lost_text += f" ({report['frames_lost']} of {report['frames_recovered'] + report['frames_lost']} ticks)"
    print(f"salvage: {report['messages_recovered']} messages recovered, {lost_text} lost, "
          f"{len(report['damaged'])} damaged region(s)" + (", file truncated" if report["truncated"] else ""))
    for d in report["damaged"]:
        print(f"  byte {d['offset']}: {d['length']} bytes skipped ({d['reason']})")


def _import(args: argparse.Namespace) -> int:
    if args.format != "ranger-daq" and (args.channel_table or args.hardware):
        raise ValueError("--channel-table and --hardware apply to --format ranger-daq only")
    if args.format == "csv":
        doc = csv_log.import_csv(args.file, args.out, force=args.force)
        text = f"wrote {args.out}: {doc['ticks']} ticks" + (" with truth" if doc["truth"] else "")
    elif args.format == "ranger-daq":
        doc = import_daq(args.file, args.out, channel_table=args.channel_table,
                         hardware=args.hardware or DEFAULT_HARDWARE, force=args.force)
        implausible = doc["implausible_readings"]
        text = (
            f"wrote {args.out}: {doc['ticks']} frames from {doc['readings']} readings "
            f"({doc['lines_out_of_order']} lines out of time order, sorted); channel table: "
            f"{doc['channel_table']}; hardware: {doc['hardware']}; {len(doc['extra_channels'])} "
            f"extra channel(s); frame fields left empty: {', '.join(doc['empty_frame_fields']) or 'none'}"
            + (f"\nimplausible readings for {doc['hardware']}: "
               + ", ".join(f"{k} {v['count']}" for k, v in implausible.items()) if implausible else "")
        )
    else:
        if not args.salvage:
            raise ValueError("--format mcap rewrites a damaged log and needs --salvage")
        doc = salvage_log(args.file, args.out, force=args.force, max_record_bytes=args.max_record_bytes)
        text = None
    if args.json:
        print_json(doc)
    elif text is None:
        _print_salvage(doc)
        print(f"wrote {args.out}: {doc['ticks_written']} ticks")
    else:
        print(text)
    return 0


def _example(args: argparse.Namespace) -> int:
    from ..datasets import examples  # imports the scenarios and the sensor models

    if args.kind == "telemetry":
        doc = examples.write_example_telemetry(args.out, seed=args.seed, seconds=args.seconds,
                                               force=args.force)
        text = (f"wrote {args.out}: {doc['lines']} telemetry lines of {len(doc['channels'])} channels, "
                f"scenario walking, seed {args.seed}")
    else:
        doc = examples.write_example_damaged(args.out, seed=args.seed, seconds=args.seconds,
                                             force=args.force)
        text = (f"wrote {args.out}: scenario balance, seed {args.seed}, {doc['ticks']} ticks, cut after "
                f"{doc['bytes_written']} bytes ({doc['bytes_cut']} bytes lost)")
    if args.json:
        print_json(doc)
    else:
        print(text)
    return 0


def _export(args: argparse.Namespace) -> int:
    out = args.out
    if out is None:
        out = args.file[:-5] + ".csv" if args.file.endswith(".mcap") else args.file + ".csv"
    reader = LogReader(args.file, salvage=args.salvage, max_record_bytes=args.max_record_bytes)
    if args.topics is None:
        topics = ([FRAMES_TOPIC] if FRAMES_TOPIC in reader.topics else []) + topic_csv.output_topics(reader)
    else:
        topics = [t.strip() for t in args.topics.split(",") if t.strip()]
    if not topics:
        raise ValueError(f"{args.file} has no frames, estimate or error topic; name one with --topics")
    others = [t for t in topics if t != FRAMES_TOPIC]
    for path in ([out] if FRAMES_TOPIC in topics else []) + [topic_csv.topic_path(out, t) for t in others]:
        check_output(path, args.force)  # before anything is written
    doc = {}
    if FRAMES_TOPIC in topics:
        doc = csv_log.export_csv(args.file, out, force=args.force, salvage=args.salvage,
                                 max_record_bytes=args.max_record_bytes)
        doc["out"] = out
    doc["topics"] = topic_csv.export_topics(args.file, out, others, force=args.force, salvage=args.salvage,
                                            max_record_bytes=args.max_record_bytes)
    if args.json:
        print_json(doc)
        return 0
    if FRAMES_TOPIC in topics:
        extra = doc["extra_channels_not_exported"]
        print(f"wrote {out}: {doc['ticks']} ticks" + (" with truth" if doc["truth"] else "")
              + (f" ({extra} extra channel(s) are not part of the CSV)" if extra else ""))
    for topic, written in doc["topics"].items():
        print(f"wrote {written['out']}: {written['rows']} rows of {topic}")
    return 0
