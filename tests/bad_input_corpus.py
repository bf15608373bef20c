"""Write the bad-input corpus (:mod:`bad_inputs`): every case's input files under
``OUTDIR/KIND-NAME/`` and ``OUTDIR/cases.json`` (name, kind, expected error or recovery).

Usage: ``python tests/bad_input_corpus.py OUTDIR``. ``tests/test_bad_input_corpus.py`` runs the
same cases in-process.
"""

import sys
from pathlib import Path

from bad_inputs import write_corpus

if __name__ == "__main__":
    target = Path(sys.argv[1] if len(sys.argv) > 1 else "bad-input-corpus")
    print(f"wrote {write_corpus(target)} cases to {target}")
