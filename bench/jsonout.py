"""bench/results.json as standard JSON: a figure that was not measured (NaN, ±inf: a run without a page has
no page latency) is written as null, and NumPy scalars and arrays as plain numbers and lists."""

from __future__ import annotations

import json
import math

import numpy as np


def finite(value):
    """`value` with every non-finite float (Python or NumPy) None, NumPy scalars and arrays plain Python."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [finite(v) for v in value]
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def dumps(results: dict) -> str:
    """The text of results.json (strict JSON: it refuses what `finite` did not make plain)."""
    return json.dumps(finite(results), indent=1, allow_nan=False) + "\n"
