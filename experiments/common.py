"""Small helpers shared by the experiment scripts: JSON-safe numbers, table
formatting, atomic JSON files, a headless pyplot."""
from __future__ import annotations

import json
import math
import os

import jax
import numpy as np


def json_float(x):
    """JSON-safe float (inf/nan -> None)."""
    x = float(x)
    return x if math.isfinite(x) else None


def json_list(x):
    """A flat list of JSON-safe floats."""
    return [json_float(v) for v in np.ravel(np.asarray(x))]


def sci(x, digits=1):
    """Scientific notation for tables; ``None`` (never settled) prints as "never"."""
    if x is None:
        return "never"
    return f"{x:.{digits}e}"


def write_json(path: str, data: dict) -> None:
    """Write strict JSON atomically (temp file + rename)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2, allow_nan=False)
    os.replace(tmp, path)


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def to_numpy(tree):
    return jax.tree_util.tree_map(np.asarray, tree)
