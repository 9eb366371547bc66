#!/usr/bin/env python3
"""Run one of the studies of scripts/studies/ by name, with that study's own flags.

    .venv/bin/python scripts/study.py --list
    .venv/bin/python scripts/study.py holdout_table --duration 100 --draws 5 \
        --plot docs/img/holdout.png
    .venv/bin/python scripts/study.py plant_report --help

A study runs an experiment beyond the everyday ``lct-ff`` commands (the estimation bounds, the
hold-out families, the plant's mutations, the calibration figures) and prints its figures or
draws the PNG that docs/ shows; ``<name> --help`` lists its flags. The runner is
scripts/benchmark.py's, over this folder.
"""
from __future__ import annotations

from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchmark  # noqa: E402 - the runner, beside this file

if __name__ == '__main__':
    sys.exit(benchmark.main(here=Path(__file__).resolve().parent / 'studies', doc=__doc__,
                            what='study'))
