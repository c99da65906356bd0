"""Files: a write that never leaves a partial file, and output locations checked before any work
starts (one line naming the option and the problem).

:func:`check_out_dir` is for a folder a command fills (``run``, ``compare``, ``sweep``,
``validate --out``), :func:`check_out_file` for one file it writes (``export``, ``tune --out``).
Neither creates anything: they find the nearest existing ancestor and probe that it is a
writable folder.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path

from bipedbench.core.errors import SpecError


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


def _existing_ancestor(path: Path, what: str) -> Path:
    """The nearest existing path at or above ``path`` ("." or "/" at the latest); a ``..`` in
    the part still to be created is refused (the OS resolves it only once that part exists)."""
    ancestor = next((p for p in (path, *path.parents) if p.exists()), Path("."))
    if ".." in path.parts[len(ancestor.parts):]:
        raise SpecError(what, str(path), f"has '..' below {ancestor / path.parts[len(ancestor.parts)]}, "
                                         "which does not exist")
    return ancestor


def _check_writable_folder(folder: Path, path: Path, what: str) -> None:
    """``folder`` (an existing ancestor of ``path``) is a folder in which a file can be created."""
    if not folder.is_dir():
        raise SpecError(what, str(path), f"is under {folder}, which is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise SpecError(what, str(path), f"is not writable ({folder}: {err.strerror})") from None


def check_out_dir(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a folder that outputs can be written into (it may not exist yet)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise SpecError(what, str(path), "is a file; a folder is needed here")
    _check_writable_folder(_existing_ancestor(path, what), path, what)
    return path


def check_out_file(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a file that can be written (it may not exist yet; an existing one is replaced)."""
    text, path = str(path), Path(path)
    if path.is_dir() or text.endswith(("/", os.sep)) or path.name in ("", ".", ".."):
        raise SpecError(what, text, "is a folder; a file name is needed here")
    if path.exists() and not path.is_file():
        raise SpecError(what, str(path), "is not a regular file")
    if path.exists() and not os.access(path, os.W_OK):
        raise SpecError(what, str(path), "is a read-only file")
    _check_writable_folder(_existing_ancestor(path.parent, what), path, what)
    return path


__all__ = ["atomic_write", "check_out_dir", "check_out_file", "safe_name"]
