"""Where robot and gripper descriptions live: the repository's ``robots/`` folder."""

from __future__ import annotations

import os
from pathlib import Path


def robots_dir() -> Path:
    """The ``robots/`` folder (``TACUMI_ROBOTS_DIR`` overrides the repository's)."""
    override = os.environ.get("TACUMI_ROBOTS_DIR")
    return Path(override) if override else Path(__file__).resolve().parents[2] / "robots"
