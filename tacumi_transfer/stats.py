"""Summary statistics the toolkit reports over repeated runs (training seeds, a dataset's demos)."""

from __future__ import annotations

import numpy as np


def spread(values: list[float | None]) -> dict:
    """``{mean, sd, values}``: sample standard deviation (ddof 1); None entries are left out of both, and
    mean / sd are None with no value / fewer than two."""
    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return {"mean": float(v.mean()) if len(v) else None, "sd": float(v.std(ddof=1)) if len(v) > 1 else None,
            "values": list(values)}
