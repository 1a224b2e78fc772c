"""Generators of the measured documents in docs/: each is ``python -m guf.experiments.studies.NAME [--out docs]``."""

from __future__ import annotations

import argparse
from pathlib import Path


def parse_out(doc: str) -> Path:
    """The ``--out`` folder of a study's command line (default docs/), described by its module docstring."""
    ap = argparse.ArgumentParser(description=(doc or "").strip().splitlines()[0] if doc else None)
    ap.add_argument("--out", type=Path, default=Path("docs"))
    return ap.parse_args().out
