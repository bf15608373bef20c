"""Every code block of README.md and docs/*.md works as written.

* Each ``python`` block runs as a script in a fresh interpreter (a subprocess, cwd a temporary
  directory) and must exit 0. A block that would take minutes (the closed-loop studies run
  hundreds of 60 s trials) declares its sizes as top-level assignments (``TRIALS = 50``,
  ``SECONDS = 60.0``); the test rewrites those lines (:data:`CHEAP`) so that the same code runs in
  seconds. That is the only change: no library switch, no environment variable, the reader's copy
  is the real study. A block whose sizes the test does not know runs at full size.
* Each ``ranger-est`` command line of a ``bash`` block must parse with the real CLI parser: an
  unknown subcommand, flag or choice in the docs fails the test (the commands are not run: some
  take minutes; the CLI tests run them).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from ranger_est.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: Top-level size assignments of the docs' blocks -> the cheap value the test runs them with.
CHEAP = {
    "TRIALS": "1",
    "SECONDS": "1.0",
    "CLOSED_LOOP_TRIALS": "1",
    "PAPER_TRIALS": "1",
    "FIX_TRIALS": "1",
    "ABLATION_TRIALS": "1",
    "GYRO_TRIALS": "1",
    "GYRO_SCALES": "(1, 0)",
    "HARDWARE_TRIALS": "1",
}

_FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.MULTILINE | re.DOTALL)


def _blocks(language: str) -> list[tuple[str, int, str]]:
    """(file name, line of the block's first code line, code) of every ``language`` block."""
    out = []
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        for m in _FENCE.finditer(text):
            if m.group(1) == language:
                line = text.count("\n", 0, m.start(2)) + 1
                out.append((path.relative_to(ROOT).as_posix(), line, m.group(2)))
    return out


PYTHON_BLOCKS = _blocks("python")
BASH_BLOCKS = _blocks("bash")


def cheap_version(code: str) -> tuple[str, set[str]]:
    """``code`` with the top-level size assignments of :data:`CHEAP` rewritten; the names used."""
    used = set()

    def rewrite(m: re.Match) -> str:
        used.add(m.group(1))
        return f"{m.group(1)} = {CHEAP[m.group(1)]}"

    pattern = re.compile(rf"^({'|'.join(CHEAP)}) = [^#\n]*", re.MULTILINE)
    return pattern.sub(rewrite, code), used


def test_the_docs_have_blocks_and_every_cheap_size_is_used():
    assert len(PYTHON_BLOCKS) >= 4 and len(BASH_BLOCKS) >= 6
    used = set().union(*(cheap_version(code)[1] for _, _, code in PYTHON_BLOCKS))
    assert used == set(CHEAP), f"sizes no block declares any more: {sorted(set(CHEAP) - used)}"


@pytest.fixture(scope="module")
def running_blocks(tmp_path_factory):
    """Every Python block started at once, each in its own interpreter and directory (they are
    independent; started together they take the time of the slowest instead of the sum)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env["MPLBACKEND"] = "Agg"
    procs = {}
    for name, line, code in PYTHON_BLOCKS:
        cwd = tmp_path_factory.mktemp("block")
        (cwd / "block.py").write_text(cheap_version(code)[0], encoding="utf-8")
        procs[(name, line)] = subprocess.Popen([sys.executable, "block.py"], cwd=cwd, env=env, text=True,
                                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    yield procs
    for proc in procs.values():
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.parametrize(("name", "line"), [(n, line) for n, line, _ in PYTHON_BLOCKS],
                         ids=[f"{n}:{line}" for n, line, _ in PYTHON_BLOCKS])
def test_python_block_runs_as_a_script(name, line, running_blocks):
    proc = running_blocks[(name, line)]
    _, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, f"{name}:{line} exited {proc.returncode}:\n{stderr[-3000:]}"


def command_lines(code: str) -> list[list[str]]:
    """The argument lists of every ``ranger-est`` command in a shell block (continuation lines
    joined, comments dropped, commands split at ``&&``, ``||``, ``;`` and ``|``)."""
    commands = []
    for logical in code.replace("\\\n", " ").splitlines():
        words = shlex.split(logical, comments=True)
        current: list[str] = []
        for word in [*words, ";"]:
            if word in ("&&", "||", ";", "|"):
                if current and current[0] == "ranger-est":
                    commands.append(current[1:])
                current = []
            else:
                current.append(word)
    return commands


def test_command_lines_are_split_and_a_bad_flag_fails_to_parse():
    lines = command_lines("pip install -e . && ranger-est balance --compare \\\n  --out d  # main\n"
                          "ranger-est simulate --theta0 0.1 | jq .\n")
    assert lines == [["balance", "--compare", "--out", "d"], ["simulate", "--theta0", "0.1"]]
    with pytest.raises(SystemExit):
        build_parser().parse_args(["simulate", "--no-such-flag"])


@pytest.mark.parametrize(("name", "line", "code"), BASH_BLOCKS,
                         ids=[f"{n}:{line}" for n, line, _ in BASH_BLOCKS])
def test_bash_block_commands_parse(name, line, code, capsys):
    parser = build_parser()
    for argv in command_lines(code):
        try:
            parser.parse_args(argv)
        except SystemExit:
            pytest.fail(f"{name}:{line}: `ranger-est {shlex.join(argv)}` does not parse: "
                        f"{capsys.readouterr().err.strip().splitlines()[-1]}")
