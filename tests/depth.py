"""How deep the property and fuzz tests search: a short, derandomized run by default (the same cases on
every run, so `make test` stays under its time), every test's full depth on fresh random cases with
PODA_FUZZ_FULL=1 (e.g. `PODA_FUZZ_FULL=1 pytest tests/test_fuzz_configs.py` before a release or after a
change to a parser). Explicit @example cases run either way. Seeded sessions that are not hypothesis's
read FULL themselves (tests/test_stance.py: seeds 0-2 per figure, 0-6 under PODA_FUZZ_FULL=1)."""

from __future__ import annotations

import os

FULL = os.environ.get("PODA_FUZZ_FULL", "") not in ("", "0")


def depth(full: int, short: int) -> dict:
    """hypothesis.settings keywords: `full` random examples under PODA_FUZZ_FULL=1, else `short`
    derandomized ones (no example database: the run does not depend on an earlier one)."""
    if FULL:
        return dict(max_examples=full)
    return dict(max_examples=short, derandomize=True, database=None)
