"""Where adafuse keeps what it fetches: the model and data cache folder."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """The model cache folder: ``$ADAFUSE_CACHE`` or ``~/.cache/adafuse/models``."""
    env = os.environ.get("ADAFUSE_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "adafuse" / "models"
