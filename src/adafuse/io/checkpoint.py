"""Atomic, resumable checkpoints shared by the backbone and fusion trainers.

``save_atomic`` writes to a temporary file in the target's folder, flushes it to disk and renames it over the
target (``os.replace``), so a crash never leaves a half-written checkpoint: the file is the old one or the new one.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from adafuse.errors import AdafuseError
from adafuse.io.atomic import atomic_open


def save_atomic(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save(obj)`` to ``path`` atomically (parent folders are created). Returns the path."""
    path = Path(path)
    with atomic_open(path, "wb") as f:
        torch.save(obj, f)
    return path


def load(path: str | os.PathLike, map_location: str | torch.device = "cpu", weights_only: bool = True) -> Any:
    """Load a checkpoint written by ``save_atomic``.

    Only tensors, numbers, strings and containers of them are accepted (``weights_only``), so loading a file
    from elsewhere cannot run code. A missing file raises ``FileNotFoundError`` naming it; a file that is not a
    torch checkpoint (a text file, an image, a truncated download) ``AdafuseError`` in one line.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location=map_location, weights_only=weights_only)
    except Exception as exc:  # noqa: BLE001 - unpickling arbitrary bytes fails in any way (KeyError for "hi\n")
        first = str(exc).strip().splitlines()[0][:120] if str(exc).strip() else type(exc).__name__
        raise AdafuseError(f"{path}: not a readable torch checkpoint ({first})") from None
