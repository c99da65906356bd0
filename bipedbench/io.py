"""File writing shared by the packages: a write that never leaves a partial file."""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Write through a temporary file in the same folder, then rename over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def safe_name(text: str) -> str:
    """``text`` as a file name: runs of characters other than letters, digits, ``_.-`` become
    ``_``, at most 80 characters."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)[:80]


__all__ = ["atomic_write", "safe_name"]
