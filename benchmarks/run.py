"""One entry point for every benchmark of the project.

Each ``benchmarks/bench_*.py`` module defines ``BENCHMARKS``, a list of functions
``fn(quick: bool) -> list[dict]``; each dict has ``name``, ``unit``, ``ours``, ``peer``,
``peer_name`` (throughputs: higher is better) and may add ``notes`` (targets, extra figures).
``ratio = ours / peer`` is added here. Ours and the peer are measured in the same run.

    python benchmarks/run.py            # readable table
    python benchmarks/run.py --json     # one JSON list
    python benchmarks/run.py --quick    # under a minute
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from ranger_est import strict_json

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the modules share benchmarks/timing.py


def discover() -> list:
    """All benchmark functions, module by module in name order."""
    functions = []
    for path in sorted(HERE.glob("bench_*.py")):
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        functions.extend(module.BENCHMARKS)
    return functions


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON list")
    parser.add_argument("--quick", action="store_true", help="short runs (under a minute)")
    parser.add_argument("--only", default="", help="substring filter on benchmark function names")
    args = parser.parse_args(argv)
    results = []
    for fn in discover():
        if args.only and args.only not in fn.__name__:
            continue
        for row in fn(args.quick):
            row["ratio"] = row["ours"] / row["peer"] if row.get("peer") else None
            results.append(row)
            if not args.json:
                ratio = f"{row['ratio']:.2f}" if row["ratio"] is not None else "n/a"
                print(
                    f"{row['name']:<48} {row['ours']:>14.4g} {row['unit']:<14} "
                    f"peer {row['peer_name']}: {row['peer']:.4g}  ratio {ratio}"
                    + (f"  ({row['notes']})" if row.get("notes") else ""),
                    flush=True,
                )
    if args.json:
        sys.stdout.write(strict_json.dumps(results) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
