"""Atomic output: a run writes into a temporary folder beside its target and renames it into
place only when everything succeeded, so a failed run leaves no half-written output."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .errors import AdaptarmError


class OutputError(AdaptarmError):
    """The output folder cannot be created or written."""


#: file that marks a folder as adaptarm's output (only such a folder is ever replaced)
MARKER = ".adaptarm-output"


def check_output_dir(out: str | os.PathLike) -> Path:
    """Check an ``--out`` folder before any work is done; return it as a Path.

    It must be a folder that does not exist yet, an empty folder, or an earlier adaptarm
    output (it holds the marker file ``.adaptarm-output``): a folder with anything else in it
    is never replaced. It must not be the current folder or one of its parents, and its parent
    must be writable.

    Raises
    ------
    OutputError
        One line naming the problem.
    """
    if not str(out).strip():
        raise OutputError("--out: must not be empty")
    out = Path(out)
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise OutputError(f"--out {out}: exists and is not a folder")
        if not (out / MARKER).exists() and any(out.iterdir()):
            raise OutputError(
                f"--out {out}: exists and holds files that are not adaptarm output; "
                "choose a new folder or empty it"
            )
    resolved = out.resolve()
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents or resolved.parent == resolved:
        raise OutputError(f"--out {out}: must not be the current folder, one of its parents or a root")
    parent = resolved.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        os.rmdir(tempfile.mkdtemp(prefix=f".{out.name}.probe-", dir=parent))
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot be written ({exc.strerror or exc})") from None
    return out


@contextlib.contextmanager
def atomic_output_dir(out: str | os.PathLike):
    """Yield a fresh temporary folder; on success it replaces ``out`` atomically.

    ``out`` is checked by :func:`check_output_dir` first. An existing ``out`` (an earlier
    adaptarm output) is replaced only after the new content is complete. On any exception the
    temporary folder is removed and ``out`` is left as it was.
    """
    out = check_output_dir(out)
    parent = out.resolve().parent
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
        (tmp / MARKER).write_text("written by adaptarm; this folder may be replaced by its next run\n")
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot be written ({exc.strerror or exc})") from None
    old = None
    try:
        yield tmp
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.replace(out, old / "prev")
            os.replace(tmp, out)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and (old / "prev").exists() and not out.exists():
            os.replace(old / "prev", out)  # put the previous output back
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def write_json(path: str | os.PathLike, data) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    _atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n")


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write text atomically."""
    _atomic_write_text(path, text)


def write_csv(path: str | os.PathLike, header: list[str], table: np.ndarray) -> None:
    """Write a numeric table with a header row, atomically."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            np.savetxt(fh, table, delimiter=",", header=",".join(header), comments="", fmt="%.10g")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _atomic_write_text(path, text: str) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
