"""Output folders and atomic files: one rule for every command that writes a folder.

**The rule.** adaptarm writes into, replaces or resumes only a folder it made. Such a folder holds a
*manifest*, ``.adaptarm-output``: JSON lines, a header (adaptarm version, command kind, for a
sweep the fingerprint of its spec) and one line per file (relative path, size, SHA-256) or
folder it wrote. A folder is adaptarm's only while every entry in it is in its manifest with the
recorded size and hash; a folder holding anything else (a file the user added or edited, a bare
``touch .adaptarm-output``) is refused with one line naming the foreign entries. A new or an
empty folder is fine. ``--out`` must not be the current folder, one of its parents, the home
folder, a root, a file or a symbolic link.

Two ways to write, both through :func:`output_folder`:

* **Staged** (``run``, ``paper``): everything is written into a fresh sibling folder
  ``.adaptarm-tmp-<name>-*``; on success its manifest is written and it is swapped into place.
  An earlier ``run``/``paper`` output there is replaced (never a sweep folder). The staging
  folder holds a lock while it is written, so the next run into the same ``--out`` removes
  the staging folders of killed runs (lock free) and never one still being written.
* **Added to** (:func:`add_to_output`): files added later to an earlier output (an animation
  of a run) are installed and recorded as in a sweep folder, under its lock.
* **In place, resumable** (``sweep``): the folder itself is the work space, so that an
  interrupted sweep keeps its finished chunks. Each file is written to a temporary name and
  installed without clobbering (below); the manifest line is appended *before* the file is put
  in place, so a ``kill -9`` at any moment leaves a folder that is still recognised. The whole
  sweep holds ``fcntl.flock`` on ``.adaptarm-lock`` in the folder: a second sweep on the same
  folder is refused, and the kernel releases the lock when its holder dies, so a stale lock
  never blocks. The sweep's fingerprint is in the header; ``--resume`` needs a matching one.
  Every temporary name made inside (``.adaptarm-tmp-*``, at any depth) is recorded in the
  manifest with its maker's pid *before* it is made; only names so recorded are removed as the
  leftovers of a killed command. Any other ``.adaptarm-tmp-*`` entry is foreign like any file.

**Why the swap is race-free (the mechanism chosen).** Renames, and a second look after the rename,
never a delete of something not looked at:

* Into a folder that was absent or empty at the check: ``rename(tmp, out)``. On POSIX a folder
  is renamed over an existing one only if that one is *empty*; anything that appeared at
  ``out`` meanwhile (a file, a folder with a ``thesis.tex``) makes the rename fail, and it is
  left as it is.
* Over an earlier output: ``rename(out, aside)`` first (whatever is at ``out`` at that instant
  moves with it), then ``aside`` is verified against the manifest read at the check. Only if it
  is still exactly that output is the new folder renamed into place and ``aside`` removed; if
  anything foreign appeared, ``aside`` is renamed back.
* A file of an in-place folder: a new name is created with ``link(tmp, target)``, which fails if
  the name exists; an existing (manifest-listed) file is first renamed aside, its hash checked,
  and only then replaced; if it changed it is linked back.

When the new result cannot be put in place it is kept beside ``out`` as
``<name>.adaptarm-new[-N]`` and the one-line error says so; nothing at ``out`` is removed.
A lock alone would not do: a user's editor does not take adaptarm's lock.

Parents of ``out`` that do not exist are created only when writing starts, and the ones created
are removed again if the command fails. Files and folders get the user's normal permissions
(0666 / 0777 less the umask), as any file the user makes, still written atomically.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import stat
import tempfile
from pathlib import Path

import numpy as np

from .errors import AdaptarmError


class OutputError(AdaptarmError):
    """The output folder cannot be created, written, replaced or resumed."""


#: the manifest that makes a folder adaptarm's output (JSON lines)
MANIFEST = ".adaptarm-output"
#: lock file of an in-place (sweep) folder, held with fcntl.flock while it is written
LOCK = ".adaptarm-lock"
#: prefix of every temporary name adaptarm makes (a leftover of a killed run is adaptarm's)
TMP = ".adaptarm-tmp-"
#: kinds of output that a later run or paper study may replace
REPLACEABLE = ("run", "paper")
FORMAT = 1
#: kept for older callers: the manifest's name
MARKER = MANIFEST


# ------------------------------------------------------------------------------ permissions
def _umask() -> int:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # not thread-safe, hence only a fallback
    os.umask(mask)
    return mask


def file_mode() -> int:
    """Mode of a new file: 0666 less the umask (as ``open`` would give).

    Returns
    -------
    int
        The permission bits.
    """
    return 0o666 & ~_umask()


def dir_mode() -> int:
    """Mode of a new folder: 0777 less the umask (as ``mkdir`` would give).

    Returns
    -------
    int
        The permission bits.
    """
    return 0o777 & ~_umask()


def _tmp_prefix(name: str) -> str:
    """Prefix of a temporary name made for ``name``: :data:`TMP` and at most 40 characters of
    it, so that a temporary name stays within the file system's 255 bytes however long
    ``name`` is."""
    return f"{TMP}{name[:40]}"


def _mkdtemp(prefix: str, parent: Path) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    os.chmod(tmp, dir_mode())  # mkdtemp makes 0700
    return tmp


# ------------------------------------------------------------------------------ input files
#: what :func:`read_input` reports for each kind of file that is not a regular one
_NOT_REGULAR = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a named pipe"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def shown_path(path) -> str:
    """``path`` for a one-line message (a name with a newline or other control character is
    quoted)."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    return text if text.isprintable() else repr(text)


def _mib(limit: int) -> str:
    return f"{limit / 2**20:g} MiB"


def read_input(
    path: str | os.PathLike, *, what: str, limit: int, error: type[AdaptarmError] = AdaptarmError
) -> bytes:
    """The bytes of an input file (scenario, sweep, suite, URDF), read safely.

    Only a regular file is read (a symbolic link is followed): the file is opened with
    ``O_NONBLOCK`` and checked with ``fstat`` before anything is read, so a named pipe never
    blocks and a device (``/dev/zero``) is never read; at most ``limit`` bytes are read.

    Parameters
    ----------
    path : path
        The file.
    what : str
        What the file is, for the messages ("scenario file", "URDF file").
    limit : int
        Largest size accepted, bytes.
    error : type, default AdaptarmError
        The AdaptarmError subclass raised.

    Returns
    -------
    bytes
        The file's content.

    Raises
    ------
    AdaptarmError
        (``error``) One line naming the file: missing, not a regular file, larger than
        ``limit``, or unreadable (the OS's reason: permission denied, a symbolic link loop,
        a name too long, ...).
    """
    shown = shown_path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise error(f"{what} not found: {shown}") from None
    except PermissionError:
        raise error(f"{what} cannot be read (permission denied): {shown}") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the name
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise error(f"{what} cannot be read ({reason.lower()}): {shown}") from None
    try:
        st = os.fstat(fd)
        for test, kind in _NOT_REGULAR:
            if test(st.st_mode):
                if kind == "a directory":
                    raise error(f"{what} path is a directory, not a file: {shown}")
                raise error(f"{what} is not a regular file ({kind}): {shown}")
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{what} is not a regular file: {shown}")
        if st.st_size > limit:
            raise error(f"{what} is larger than {_mib(limit)} ({st.st_size} bytes): {shown}")
        chunks, total = [], 0
        while total <= limit:  # a file that grows while it is read is bounded as well
            block = os.read(fd, min(1 << 20, limit + 1 - total))
            if not block:
                break
            chunks.append(block)
            total += len(block)
        if total > limit:
            raise error(f"{what} is larger than {_mib(limit)}: {shown}")
        return b"".join(chunks)
    except OSError as exc:
        raise error(
            f"{what} cannot be read ({(exc.strerror or str(exc)).lower()}): {shown}"
        ) from None
    finally:
        os.close(fd)


# ------------------------------------------------------------------------------ atomic files
def _atomic_write(path, write) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f"{_tmp_prefix(path.name)}.", dir=path.parent)
    try:
        os.fchmod(fd, file_mode())  # mkstemp makes 0600
        with os.fdopen(fd, "w") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _link_new(tmp, target) -> None:
    """Put the finished file ``tmp`` at ``target`` only if nothing is there (a hard link, which
    fails if the name exists; where there are none, a check and a rename); FileExistsError if
    something is."""
    try:
        os.link(tmp, target)  # fails if the name exists: never clobbers
    except FileExistsError:
        raise
    except OSError as exc:
        if exc.errno not in (
            errno.EPERM,
            errno.EOPNOTSUPP,
            errno.EXDEV,
            errno.EMLINK,
            errno.ENOSYS,
        ):
            raise
        if os.path.lexists(target):  # no hard links here: check, then rename
            raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(target)) from None
        os.rename(tmp, target)
        return
    os.unlink(tmp)


def check_new(path: str | os.PathLike, shown: str | None = None) -> None:
    """Refuse a file name that is taken: outside its own output folders adaptarm cannot tell a
    file it wrote from the user's, so it writes only new files there.

    Parameters
    ----------
    path : path
        The file to be.
    shown : str, optional
        How to name it in the message (default: the path).

    Raises
    ------
    OutputError
        Something exists at ``path``.
    """
    if os.path.lexists(path):
        raise OutputError(
            f"{shown or path}: exists and is not a file adaptarm recorded as its "
            "own, so it is not overwritten; remove it or choose another name"
        )


def write_new(path: str | os.PathLike, write) -> None:
    """Write a new file atomically and never over anything: ``write(tmp)`` writes the whole
    file at a temporary name beside ``path``, which is then linked into place.

    Parameters
    ----------
    path : path
        The file to make; it must not exist.
    write : callable
        ``write(tmp)`` writes the file at the path ``tmp``.

    Raises
    ------
    OutputError
        ``path`` exists (it is left as it is) or cannot be written; no temporary file is left.
    """
    path = Path(path)
    check_new(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{_tmp_prefix(path.name)}.", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, file_mode())  # mkstemp makes 0600
        _link_new(tmp, path)
    except FileExistsError:
        raise OutputError(
            f"{path}: appeared while adaptarm was writing and was left as it is; "
            "nothing was written"
        ) from None
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def output_root(path: str | os.PathLike) -> Path | None:
    """The nearest folder holding ``path`` that has a manifest (``.adaptarm-output``), or None:
    a file written there must be recorded in it (:func:`add_to_output`) to keep it adaptarm's.

    Parameters
    ----------
    path : path
        A file or folder to be.

    Returns
    -------
    Path or None
        The folder (absolute), or None if no folder above ``path`` has a manifest.
    """
    p = Path(os.path.abspath(os.path.expanduser(str(path))))
    for folder in p.parents:
        if os.path.lexists(folder / MANIFEST):
            return folder
    return None


def write_json(path: str | os.PathLike, data) -> None:
    """Write JSON atomically (temporary file, then rename), with the user's permissions.

    Parameters
    ----------
    path : path
        The file.
    data : object
        JSON-serialisable data (no NaN).
    """
    text = json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n"
    _atomic_write(path, lambda fh: fh.write(text))


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write text atomically, with the user's permissions.

    Parameters
    ----------
    path : path
        The file.
    text : str
        Its content.
    """
    _atomic_write(path, lambda fh: fh.write(text))


def write_csv(path: str | os.PathLike, header: list[str], table: np.ndarray) -> None:
    """Write a numeric table with a header row, atomically, with the user's permissions.

    Parameters
    ----------
    path : path
        The file.
    header : list of str
        Column names.
    table : numpy.ndarray
        Rows of numbers.
    """
    _atomic_write(path, lambda fh: _csv_rows(fh, header, np.asarray(table)))


def _csv_rows(fh, header: list[str], table: np.ndarray) -> None:
    """The header line, then each row's numbers as ``%.10g`` joined by commas (what
    :func:`numpy.savetxt` writes with that format, a block of rows per formatting)."""
    if table.ndim != 2:
        np.savetxt(fh, table, delimiter=",", header=",".join(header), comments="", fmt="%.10g")
        return
    fh.write(",".join(header) + "\n")
    row = ",".join(["%.10g"] * table.shape[1]) + "\n"
    for start in range(0, table.shape[0], 512):
        block = table[start : start + 512]
        fh.write((row * block.shape[0]) % tuple(block.ravel().tolist()))


# ------------------------------------------------------------------------------ manifests
def _digest(path) -> dict:
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
            size += len(block)
    return {"size": size, "sha256": h.hexdigest()}


def _header(kind: str, fingerprint: str | None = None) -> dict:
    from ._version import __version__

    head = {"adaptarm_output": FORMAT, "adaptarm": __version__, "kind": kind}
    if fingerprint is not None:
        head["fingerprint"] = fingerprint
    return head


def _line(obj) -> str:
    return json.dumps(obj, sort_keys=True) + "\n"


def _safe_rel(rel) -> bool:
    return (
        isinstance(rel, str)
        and rel != ""
        and not rel.startswith("/")
        and "\\" not in rel
        and all(p not in ("", ".", "..") for p in rel.split("/"))
    )


class Manifest:
    """A parsed manifest: header, the recorded digests of each file, the recorded folders.

    Parameters
    ----------
    header : dict
        Format, adaptarm version, command kind and (in place) the spec's fingerprint.
    files : dict, optional
        Relative path -> list of recorded digests (``{"size", "sha256"}``).
    dirs : set of str, optional
        Relative paths of the folders adaptarm made.
    tmps : dict, optional
        Relative path -> pid of each temporary name adaptarm recorded before it made it (the
        only ``.adaptarm-tmp-*`` entries it ever removes there).
    """

    def __init__(
        self,
        header: dict,
        files: dict | None = None,
        dirs: set | None = None,
        tmps: dict | None = None,
    ):
        self.header = header
        self.files: dict[str, list[dict]] = files or {}  # every digest recorded for a path
        self.dirs: set[str] = dirs or set()
        self.tmps: dict[str, int] = tmps or {}  # temporary names made here -> maker's pid

    @property
    def kind(self) -> str:
        """The command that wrote the folder."""
        return self.header["kind"]

    @property
    def fingerprint(self) -> str | None:
        """The spec's fingerprint of a resumable folder (None otherwise)."""
        return self.header.get("fingerprint")

    def add_file(self, rel: str, digest: dict) -> None:
        """Record ``digest`` (size, SHA-256) for the file ``rel``.

        Parameters
        ----------
        rel : str
            Relative path with ``/``.
        digest : dict
            ``{"size": int, "sha256": str}``.
        """
        self.files.setdefault(rel, []).append(digest)

    def text(self) -> str:
        """The manifest as JSON lines (header first).

        Returns
        -------
        str
            The file's content.
        """
        lines = [_line(self.header)]
        lines += [_line({"dir": d}) for d in sorted(self.dirs)]
        lines += [_line({"file": f, **d}) for f in sorted(self.files) for d in self.files[f]]
        lines += [_line({"tmp": t, "pid": pid}) for t, pid in sorted(self.tmps.items())]
        return "".join(lines)

    def same(self, other: Manifest) -> bool:
        """Whether ``other`` records exactly the same output.

        Parameters
        ----------
        other : Manifest
            The manifest to compare with.

        Returns
        -------
        bool
            True if header, files, folders and temporary names are the same.
        """
        return (
            self.header == other.header
            and self.files == other.files
            and self.dirs == other.dirs
            and self.tmps == other.tmps
        )

    @classmethod
    def read(cls, folder: Path) -> Manifest | None:
        """The manifest of ``folder``, or None if it has none or it is not one of adaptarm's.

        Parameters
        ----------
        folder : path
            The folder.

        Returns
        -------
        Manifest or None
            The parsed manifest (a last line cut short by a kill is ignored).
        """
        path = Path(folder) / MANIFEST
        try:
            if path.is_symlink() or not path.is_file():
                return None
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            return None
        lines = text.split("\n")
        if lines and lines[-1] == "":
            lines.pop()
        elif lines:
            lines.pop()  # a last line cut short by a kill: it was never acted on
        try:
            head = json.loads(lines[0]) if lines else None
            if not (
                isinstance(head, dict)
                and head.get("adaptarm_output") == FORMAT
                and isinstance(head.get("kind"), str)
            ):
                return None
            m = cls(head)
            for line in lines[1:]:
                e = json.loads(line)
                if "dir" in e and _safe_rel(e["dir"]):
                    m.dirs.add(e["dir"])
                elif (
                    "file" in e
                    and _safe_rel(e["file"])
                    and isinstance(e.get("size"), int)
                    and isinstance(e.get("sha256"), str)
                ):
                    m.add_file(e["file"], {"size": e["size"], "sha256": e["sha256"]})
                elif (
                    "tmp" in e
                    and _safe_rel(e["tmp"])
                    and e["tmp"].rsplit("/", 1)[-1].startswith(TMP)
                    and isinstance(e.get("pid"), int)
                ):
                    m.tmps[e["tmp"]] = e["pid"]
                else:
                    return None
        except (ValueError, TypeError, AttributeError):
            return None
        return m


def _scan(root: Path) -> tuple[dict, set]:
    """Digests of every file and the set of folders under ``root`` (all adaptarm's own)."""
    files, dirs = {}, set()
    for dirpath, dirnames, filenames in os.walk(root):
        rel_dir = Path(dirpath).relative_to(root).as_posix()
        prefix = "" if rel_dir == "." else rel_dir + "/"
        for d in dirnames:
            dirs.add(prefix + d)
        for f in filenames:
            if not prefix and f in (MANIFEST, LOCK):
                continue
            files[prefix + f] = [_digest(Path(dirpath) / f)]
    return files, dirs


class _Listing:
    """What a folder holds, measured against its manifest."""

    def __init__(self):
        self.foreign: list[str] = []  # entries adaptarm did not write (or changed since)
        self.present: set[str] = set()  # manifest files present with a recorded digest
        self.leftovers: list[str] = []  # temporary names recorded in the manifest (a killed write)


def _list(root: Path, manifest: Manifest | None) -> _Listing:
    out = _Listing()

    def walk(folder: Path, prefix: str) -> None:
        for e in sorted(os.scandir(folder), key=lambda e: e.name):
            rel = prefix + e.name
            if not prefix and e.name == MANIFEST and manifest is not None:
                continue
            if (
                not prefix
                and e.name == LOCK
                and manifest is not None
                and e.is_file(follow_symlinks=False)
            ):
                continue
            if manifest is not None and rel in manifest.tmps:  # recorded before it was made
                out.leftovers.append(rel)
                continue
            if manifest is None:
                out.foreign.append(rel)
            elif e.is_dir(follow_symlinks=False):
                if rel in manifest.dirs:
                    walk(Path(e.path), rel + "/")
                else:
                    out.foreign.append(rel + "/")
            elif e.is_file(follow_symlinks=False) and rel in manifest.files:
                recorded = manifest.files[rel]
                size = e.stat(follow_symlinks=False).st_size
                if any(d["size"] == size for d in recorded) and _digest(e.path) in recorded:
                    out.present.add(rel)
                else:
                    out.foreign.append(f"{rel} (changed since adaptarm wrote it)")
            else:
                out.foreign.append(rel)

    walk(root, "")
    return out


def _names(entries: list[str], k: int = 4) -> str:
    shown = ", ".join(entries[:k])
    return shown + (f" and {len(entries) - k} more" if len(entries) > k else "")


def _foreign_error(out, entries: list[str]) -> OutputError:
    return OutputError(
        f"--out {out}: holds files that are not adaptarm output ({_names(entries)}); "
        "choose another folder or move them away"
    )


def _old_marker(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(64).startswith(b"written by adaptarm")
    except OSError:
        return False


def _inspect(out: Path, shown):
    """('absent' | 'empty' | 'output', manifest, listing) of ``out``; OutputError if it holds
    anything adaptarm did not write."""
    try:
        entries = sorted(e.name for e in os.scandir(out))
    except FileNotFoundError:
        return "absent", None, None
    except NotADirectoryError:
        raise OutputError(f"--out {shown}: exists and is not a folder") from None
    except OSError as exc:
        raise OutputError(f"--out {shown}: cannot be read ({exc.strerror or exc})") from None
    if not entries or (entries == [LOCK] and (out / LOCK).is_file()):
        return "empty", None, None
    manifest = Manifest.read(out)
    if manifest is None:
        if _old_marker(out / MANIFEST):
            raise OutputError(
                f"--out {shown}: was written by an adaptarm without manifests, which cannot tell "
                "your files from its own there; move it away or choose another folder"
            )
        raise _foreign_error(shown, entries)
    listing = _list(out, manifest)
    if listing.foreign:
        raise _foreign_error(shown, listing.foreign)
    return "output", manifest, listing


# ------------------------------------------------------------------------------ the checks
def _out_path(out) -> tuple[Path, str]:
    if out is None or not str(out).strip():
        raise OutputError("--out: must not be empty")
    shown = str(out)
    path = Path(os.path.expanduser(shown))
    path = Path(os.path.abspath(path))
    if path.is_symlink():
        raise OutputError(f"--out {shown}: is a symbolic link; give the folder itself")
    resolved = path.resolve()
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise OutputError(f"--out {shown}: must not be the current folder or one of its parents")
    if resolved.parent == resolved:
        raise OutputError(f"--out {shown}: must not be a root folder")
    with contextlib.suppress(RuntimeError, KeyError):
        if resolved == Path.home().resolve():
            raise OutputError(f"--out {shown}: must not be the home folder")
    if path.exists() and not path.is_dir():
        raise OutputError(f"--out {shown}: exists and is not a folder")
    return path, shown


def _check_parent(path: Path, shown: str) -> None:
    """The nearest existing ancestor must be a writable folder (nothing is created here)."""
    anc = path.parent
    while not anc.exists():
        if anc.is_symlink():  # a dangling link on the way
            raise OutputError(f"--out {shown}: cannot be written ({anc} is a broken link)")
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"--out {shown}: cannot be written ({anc} is not a folder)")
    try:  # a folder made and removed again: permissions, read-only and pseudo file systems
        os.rmdir(tempfile.mkdtemp(prefix=f"{TMP}probe-", dir=anc))
    except OSError as exc:
        where = "" if anc == path.parent else f" in {anc}"
        raise OutputError(
            f"--out {shown}: cannot be written ({exc.strerror or exc}{where})"
        ) from None


def _rule(
    kind: str,
    shown: str,
    state: str,
    manifest: Manifest | None,
    *,
    resumable: bool,
    resume: bool,
    fingerprint: str | None,
) -> None:
    if state != "output":
        return
    assert manifest is not None  # an "output" folder is one with a manifest (_inspect)
    if not resumable:
        if manifest.kind == "sweep":
            raise OutputError(
                f"--out {shown}: holds an adaptarm sweep; a {kind} does not replace "
                "it: choose another folder or remove it"
            )
        if manifest.kind not in REPLACEABLE:
            raise OutputError(
                f"--out {shown}: holds an adaptarm {manifest.kind} output that a "
                f"{kind} does not replace"
            )
        return
    if manifest.kind != kind:
        raise OutputError(
            f"--out {shown}: holds an adaptarm {manifest.kind} output; a {kind} "
            f"writes only into a new or empty folder or resumes its own"
        )
    if not resume:
        raise OutputError(
            f"--out {shown}: holds a {kind} already; pass --resume to finish it or "
            "choose another folder"
        )
    if manifest.fingerprint != fingerprint:
        raise OutputError(
            f"--out {shown}: was made by a different {kind} (file, base scenario "
            "or seed changed); cannot resume it"
        )


def _lock_holder(out: Path) -> int | None:
    """The pid holding the lock of ``out`` if another process holds it, else None."""
    import fcntl

    try:
        fd = os.open(out / LOCK, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return _read_pid(fd)
    except OSError:  # no locks here (some network file systems): taking it will tell
        return None
    finally:
        os.close(fd)  # closing releases a lock taken here
    return None


def _read_pid(fd: int) -> int:
    try:
        return int(os.pread(fd, 32, 0).decode().strip() or 0)
    except (OSError, ValueError):
        return 0


def _busy_error(shown: str, pid: int) -> OutputError:
    who = f" (pid {pid})" if pid else ""
    return OutputError(
        f"--out {shown}: another adaptarm command{who} is writing there; wait "
        "for it to end or choose another folder"
    )


def check_output_dir(
    out: str | os.PathLike,
    kind: str = "run",
    *,
    resume: bool = False,
    fingerprint: str | None = None,
) -> Path:
    """Check an ``--out`` folder before any work is done (nothing is created); return it.

    Parameters
    ----------
    out : path
        The folder.
    kind : str
        What will write it: ``"run"``, ``"paper"`` (staged, may replace an earlier run or
        paper output) or ``"sweep"`` (in place).
    resume : bool
        For an in-place kind: whether ``--resume`` was given.
    fingerprint : str, optional
        For an in-place kind: the fingerprint of the validated spec.

    Returns
    -------
    Path
        The folder (``~`` expanded).

    Raises
    ------
    OutputError
        One line naming the problem: a forbidden path, foreign entries, another sweep or a
        different one.
    """
    _check(out, kind, resume=resume, fingerprint=fingerprint)
    return Path(os.path.expanduser(str(out)))


def _check(out, kind: str, *, resume: bool = False, fingerprint: str | None = None):
    path, shown = _out_path(out)
    try:
        state, manifest, _ = _inspect(path, shown)
    except OutputError:
        # a file the command writing there has made but not yet recorded looks foreign: the
        # lock's holder is the answer then, not the file
        pid = _lock_holder(path) if path.is_dir() else None
        if pid is not None:
            raise _busy_error(shown, pid) from None
        raise
    _rule(
        kind,
        shown,
        state,
        manifest,
        resumable=fingerprint is not None,
        resume=resume,
        fingerprint=fingerprint,
    )
    if state != "absent":
        pid = _lock_holder(path)
        if pid is not None:
            raise _busy_error(shown, pid)
    _check_parent(path, shown)
    return path, shown, state, manifest


# ------------------------------------------------------------------------------ parents
def _make_parents(folder: Path, shown: str) -> list[Path]:
    """Create the missing ancestors of a path (``folder`` included); return those created,
    outermost first. OutputError (one line) if one cannot be made; none is left then."""
    created = []
    try:
        missing = []
        p = folder
        while not p.exists():
            missing.append(p)
            p = p.parent
        for p in reversed(missing):
            try:
                os.mkdir(p)
            except FileExistsError:
                continue
            created.append(p)
    except OSError as exc:
        _remove_created(created)
        raise _as_output_error(exc, shown) from None
    return created


def _remove_created(created: list[Path]) -> None:
    for p in reversed(created):
        try:
            os.rmdir(p)  # only if still empty: whatever someone put there stays
        except OSError:
            break


def _as_output_error(exc: OSError, shown: str) -> OutputError:
    where = f": {exc.filename}" if exc.filename else ""
    return OutputError(f"--out {shown}: cannot be written ({exc.strerror or exc}{where})")


# ------------------------------------------------------------------------------ staged swap
def _keep_aside(tmp: Path, out: Path) -> Path | None:
    """Move the new result beside ``out`` under a free ``<name>.adaptarm-new[-N]`` name."""
    for i in range(1, 100):
        target = out.with_name(f"{out.name}.adaptarm-new" + (f"-{i}" if i > 1 else ""))
        try:
            os.rename(tmp, target)  # over nothing or an empty folder only
            return target
        except OSError:
            continue
    shutil.rmtree(tmp, ignore_errors=True)
    return None


def _kept(where: Path | None) -> str:
    return f"the new result is in {where}" if where else "the new result was removed"


def _swap_in(tmp: Path, out: Path, shown: str, old: Manifest | None) -> None:
    """Put the finished folder ``tmp`` at ``out`` (see the module docstring)."""
    if old is None:
        try:
            os.rename(tmp, out)
            return
        except FileNotFoundError:
            raise
        except OSError:
            where = _keep_aside(tmp, out)
            raise OutputError(
                f"--out {shown}: something appeared there while adaptarm was "
                f"writing and was left as it is; {_kept(where)}"
            ) from None
    with _held_lock(out) as busy:  # an adaptarm command adding files there: leave it be
        if busy is not None:
            where = _keep_aside(tmp, out)
            raise OutputError(f"{_busy_error(shown, busy)}; {_kept(where)}")
        return _swap_over(tmp, out, shown, old)


@contextlib.contextmanager
def _held_lock(out: Path):
    """Hold the lock of the folder ``out`` if it has a lock file; yield None, or the pid of
    the process that holds it."""
    import fcntl

    try:
        fd = os.open(out / LOCK, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        yield None
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield _read_pid(fd) or 0
            return
        except OSError:
            pass
        yield None
    finally:
        os.close(fd)


def _swap_over(tmp: Path, out: Path, shown: str, old: Manifest) -> None:
    aside = _mkdtemp(f"{_tmp_prefix(out.name)}-old-", out.parent)
    prev = aside / "prev"
    try:
        os.rename(out, prev)
    except FileNotFoundError:  # removed meanwhile: place the new folder as into a new one
        os.rmdir(aside)
        return _swap_in(tmp, out, shown, None)
    except OSError as exc:
        os.rmdir(aside)
        raise OutputError(f"--out {shown}: cannot be replaced ({exc.strerror or exc})") from None
    try:
        now = Manifest.read(prev)
        listing = _list(prev, now) if now is not None else None
        problem = None
        if now is None or not now.same(old):
            problem = ["its manifest"]
        elif listing is not None and listing.foreign:
            problem = listing.foreign
    except OSError:
        problem = ["(it cannot be read)"]
    if problem:
        try:
            os.rename(prev, out)
            os.rmdir(aside)
            back = "left as it was"
        except OSError:
            back = f"it was moved to {prev}"
        where = _keep_aside(tmp, out)
        raise OutputError(
            f"--out {shown}: changed while adaptarm was writing "
            f"({_names(problem)}); {back}; {_kept(where)}"
        )
    try:
        os.rename(tmp, out)
    except OSError:
        where = _keep_aside(tmp, out)
        shutil.rmtree(aside, ignore_errors=True)  # verified: exactly the earlier output
        raise OutputError(
            f"--out {shown}: something appeared there while adaptarm was "
            f"writing and was left as it is; {_kept(where)}"
        ) from None
    shutil.rmtree(aside, ignore_errors=True)


# ------------------------------------------------------------------------------ in place
class ResumableFolder:
    """An in-place output folder (a sweep's), made by :func:`output_folder`.

    Files are installed one by one, each recorded in the manifest before it is put in place
    and never written over anything foreign.

    Parameters
    ----------
    path : Path
        The folder.
    shown : str
        The folder as the user wrote it (for messages).
    manifest : Manifest
        Its manifest.
    present : set of str
        Files of an earlier, interrupted run that are present and verified.

    Attributes
    ----------
    path : Path
        The folder.
    present : set of str
        Files of an earlier, interrupted run that are present and verified.
    """

    def __init__(self, path: Path, shown: str, manifest: Manifest, present: set[str]):
        self.path = path
        self._shown = shown
        self.manifest = manifest
        self.present = set(present)
        #: keep the folder if the command fails (set once it holds work worth resuming)
        self.keep = bool(present)
        self._count = 0

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def has(self, rel: str) -> bool:
        """Whether ``rel`` is a file of this folder that adaptarm wrote (and verified).

        Parameters
        ----------
        rel : str
            Relative path with ``/``.

        Returns
        -------
        bool
            True if present with a recorded digest.
        """
        return rel in self.present

    def _append(self, entry: dict) -> None:
        fd = os.open(self.path / MANIFEST, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, _line(entry).encode())
        finally:
            os.close(fd)

    def _record_tmp(self, parent_rel: str, name: str) -> Path:
        """Record the temporary name ``name`` in the folder ``parent_rel`` ("" for the top)
        with this process's pid *before* it is made, and return its path: only names
        recorded so are ever removed as adaptarm's leftovers."""
        rel = f"{parent_rel}/{name}" if parent_rel else name
        self._append({"tmp": rel, "pid": os.getpid()})
        self.manifest.tmps[rel] = os.getpid()
        return self.path / rel

    def _tmp_name(self, name: str) -> str:
        self._count += 1
        return f"{_tmp_prefix(name)}.{os.getpid()}.{self._count}"

    def ensure_dir(self, rel: str) -> Path:
        """Create the folder ``rel`` (and its parents) inside, recorded in the manifest.

        Parameters
        ----------
        rel : str
            Relative path with ``/``.

        Returns
        -------
        Path
            The folder.
        """
        parts = [p for p in rel.split("/") if p]
        for k in range(1, len(parts) + 1):
            sub = "/".join(parts[:k])
            p = self.path / sub
            if sub in self.manifest.dirs:
                if not (p.is_dir() and not p.is_symlink()):
                    os.mkdir(p)
                continue
            if os.path.lexists(p):
                raise OutputError(
                    f"--out {self._shown}: {sub} appeared while adaptarm was "
                    "writing and was left as it is"
                )
            self._append({"dir": sub})
            self.manifest.dirs.add(sub)
            os.mkdir(p)
        return self.path / rel

    def temp_path(self, rel: str) -> Path:
        """A fresh temporary name beside ``rel`` (same file system) for :meth:`install`.

        Parameters
        ----------
        rel : str
            Relative path with ``/`` of the file to be.

        Returns
        -------
        Path
            A name that does not exist yet.
        """
        parent_rel, _, name = rel.rpartition("/")
        if parent_rel:
            self.ensure_dir(parent_rel)
        return self._record_tmp(parent_rel, self._tmp_name(name))

    def write_with(self, rel: str, write) -> None:
        """``write(path)`` writes a temporary file, which is then installed as ``rel``.

        Parameters
        ----------
        rel : str
            Relative path with ``/``.
        write : callable
            ``write(path)`` writes the whole file at ``path``.
        """
        tmp = self.temp_path(rel)
        try:
            write(tmp)
            self.install(tmp, rel)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)

    def write_json(self, rel: str, data) -> None:
        """Write JSON as ``rel`` (atomic, recorded).

        Parameters
        ----------
        rel : str
            Relative path with ``/``.
        data : object
            JSON-serialisable data (no NaN).
        """
        text = json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n"
        self.write_with(rel, lambda p: Path(p).write_text(text))

    def install(self, tmp: Path, rel: str) -> None:
        """Put the finished file ``tmp`` (inside this folder) at ``rel``.

        A new name is made without clobbering; an earlier adaptarm file is replaced only after
        checking that it is unchanged.

        Parameters
        ----------
        tmp : Path
            The finished file, on this folder's file system; it is moved.
        rel : str
            Relative path with ``/``.

        Raises
        ------
        OutputError
            Something adaptarm did not write appeared at ``rel``, or its file there changed.
        """
        if not _safe_rel(rel):
            raise ValueError(f"not a relative path inside the folder: {rel!r}")
        if "/" in rel:
            self.ensure_dir(rel.rsplit("/", 1)[0])
        target = self.path / rel
        digest = _digest(tmp)
        recorded = list(self.manifest.files.get(rel, []))
        self._append({"file": rel, **digest})  # first the record, then the file
        self.manifest.add_file(rel, digest)
        if os.path.lexists(target):
            if not recorded:
                raise OutputError(
                    f"--out {self._shown}: {rel} appeared while adaptarm was "
                    "writing and was left as it is"
                )
            aside = self._record_tmp(rel.rpartition("/")[0], self._tmp_name(f"old-{target.name}"))
            os.rename(target, aside)
            if aside.is_symlink() or not aside.is_file() or _digest(aside) not in recorded:
                try:
                    os.link(aside, target)
                    os.unlink(aside)
                    left = "left as it is"
                except OSError:
                    left = f"it is now {aside}"
                raise OutputError(
                    f"--out {self._shown}: {rel} was changed while adaptarm was writing; {left}"
                )
            self._place(tmp, target, rel)
            os.unlink(aside)
        else:
            self._place(tmp, target, rel)
        self.present.add(rel)

    def _place(self, tmp: Path, target: Path, rel: str) -> None:
        try:
            _link_new(tmp, target)
        except FileExistsError:
            raise OutputError(
                f"--out {self._shown}: {rel} appeared while adaptarm was writing "
                "and was left as it is"
            ) from None

    @contextlib.contextmanager
    def staged(self):
        """Yield a temporary folder inside; on success every file in it is installed.

        Each file keeps its relative path, so a writer that only knows paths writes into this
        folder safely.

        Yields
        ------
        Path
            The temporary folder (removed afterwards).
        """
        stage = self._record_tmp("", self._tmp_name("stage"))
        os.mkdir(stage)  # 0777 less the umask
        try:
            yield stage
            for dirpath, dirnames, filenames in os.walk(stage):
                dirnames.sort()
                rel_dir = Path(dirpath).relative_to(stage).as_posix()
                prefix = "" if rel_dir == "." else rel_dir + "/"
                for d in dirnames:
                    self.ensure_dir(prefix + d)
                for f in sorted(filenames):
                    self.install(Path(dirpath) / f, prefix + f)
        finally:
            shutil.rmtree(stage, ignore_errors=True)

    def _remove_own(self) -> bool:
        """Remove what adaptarm wrote here (files with a recorded digest, its folders, manifest
        and lock), never anything else; True if the folder is then empty."""
        try:
            listing = _list(self.path, self.manifest)
        except OSError:
            return False
        for rel in sorted(listing.present) + listing.leftovers:
            p = self.path / rel
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    os.unlink(p)
        for rel in sorted(self.manifest.dirs, key=lambda r: -r.count("/")):
            with contextlib.suppress(OSError):
                os.rmdir(self.path / rel)
        for name in (MANIFEST, LOCK):
            with contextlib.suppress(OSError):
                os.unlink(self.path / name)
        try:
            return not any(os.scandir(self.path))
        except OSError:
            return False


def _must_be_output(state: str, shown: str) -> None:
    if state != "output":
        raise OutputError(f"--out {shown}: is not an adaptarm output folder")


@contextlib.contextmanager
def _resumable(out, kind: str, fingerprint: str | None, resume: bool, extend: bool = False):
    import fcntl

    if extend:
        path, shown = _out_path(out)
        _must_be_output(_inspect(path, shown)[0], shown)
        created = []
    else:
        path, shown, _, _ = _check(out, kind, resume=resume, fingerprint=fingerprint)
        created = _make_parents(path.parent, shown)
    made = False
    fd = None
    folder = None
    try:
        try:
            if not extend:
                os.mkdir(path)
                made = True
        except FileExistsError:
            pass
        fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _read_pid(fd)
            os.close(fd)
            fd = None
            raise _busy_error(shown, pid) from None
        if os.fstat(fd).st_ino != os.stat(path / LOCK).st_ino:  # removed by its last holder
            raise _busy_error(shown, 0)
        # under the lock: look again, the folder may have changed since the check
        state, manifest, listing = _inspect(path, shown)
        if extend:
            _must_be_output(state, shown)
        else:
            _rule(
                kind, shown, state, manifest, resumable=True, resume=resume, fingerprint=fingerprint
            )
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        if state == "output":
            for rel in listing.leftovers:  # recorded temporary names of a killed command
                p = path / rel
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    with contextlib.suppress(OSError):
                        os.unlink(p)
            present = listing.present
        else:
            manifest = Manifest(_header(kind, fingerprint))
            fdm = os.open(path / MANIFEST, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            with os.fdopen(fdm, "w") as fh:
                fh.write(manifest.text())
            present = set()
        folder = ResumableFolder(path, shown, manifest, present)
        folder.keep = folder.keep or extend
        yield folder
    except BaseException as exc:
        if folder is not None and not folder.keep:
            if folder._remove_own() and made:
                with contextlib.suppress(OSError):
                    os.rmdir(path)
            _remove_created(created)
        elif folder is None and made:
            if fd is not None:  # the lock file is ours
                with contextlib.suppress(OSError):
                    os.unlink(path / LOCK)
            with contextlib.suppress(OSError):
                os.rmdir(path)
            _remove_created(created)
        else:
            _remove_created(created)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise _as_output_error(exc, shown) from None
        raise
    finally:
        if fd is not None:
            os.close(fd)  # releases the lock


# ------------------------------------------------------------------------------ one entry
@contextlib.contextmanager
def output_folder(
    out: str | os.PathLike, kind: str, *, fingerprint: str | None = None, resume: bool = False
):
    """The one way a command writes its ``--out`` folder (see the module docstring).

    Parameters
    ----------
    out : path
        The ``--out`` folder.
    kind : str
        The command: ``"run"``, ``"paper"``, ``"sweep"``, ... (stored in the manifest).
    fingerprint : str, optional
        Given for a resumable, in-place folder (a sweep): the hash of the validated spec.
    resume : bool
        With ``fingerprint``: continue a folder of the same fingerprint.

    Yields
    ------
    Path or ResumableFolder
        Staged (no ``fingerprint``): a fresh temporary folder to write into; on success it gets
        its manifest and is swapped into place, on any exception it is removed together with
        the parents created for it. In place: a :class:`ResumableFolder` holding the lock.

    Raises
    ------
    OutputError
        One line: the folder is refused, cannot be written, or changed while written.
    """
    if fingerprint is not None:
        with _resumable(out, kind, fingerprint, resume) as folder:
            yield folder
        return
    path, shown, state, old = _check(out, kind)
    created = _make_parents(path.parent, shown)
    tmp = None
    lock = None
    try:
        _clear_stale(path.parent, f"{_tmp_prefix(path.name)}-")
        tmp = _mkdtemp(f"{_tmp_prefix(path.name)}-", path.parent)
        lock = _lock_new(tmp)
        yield tmp
        files, dirs = _scan(tmp)
        m = Manifest(_header(kind), files, dirs)
        fdm = os.open(tmp / MANIFEST, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fdm, "w") as fh:
            fh.write(m.text())
        _swap_in(tmp, path, shown, old)
        with contextlib.suppress(OSError):
            os.unlink(path / LOCK)  # in place now: no longer a staging folder
    except BaseException as exc:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        _remove_created(created)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise _as_output_error(exc, shown) from None
        raise
    finally:
        if lock is not None:
            os.close(lock)


def _lock_new(folder: Path) -> int:
    """Create ``folder/.adaptarm-lock`` already locked (flock, then rename into place), so
    that :func:`_clear_stale` never sees it unlocked; return its descriptor."""
    import fcntl

    tmp = folder / f"{TMP}lock"
    fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    os.rename(tmp, folder / LOCK)
    return fd


def _clear_stale(parent: Path, prefix: str) -> None:
    """Remove staging folders ``prefix*`` of runs that were killed: those whose lock file (with
    the pid of the run that made it) is no longer held (a run holds it until its folder is in
    place). A folder without such a lock file (the earlier output moved aside during a swap, a
    folder of the user's) is never touched."""
    import fcntl

    try:
        entries = [
            e
            for e in os.scandir(parent)
            if e.name.startswith(prefix) and e.is_dir(follow_symlinks=False)
        ]
    except OSError:
        return
    for e in entries:
        try:
            fd = os.open(Path(e.path) / LOCK, os.O_RDONLY | os.O_NOFOLLOW)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        if not _read_pid(fd):  # not a lock adaptarm wrote (it holds the maker's pid)
            os.close(fd)
            continue
        try:
            shutil.rmtree(e.path, ignore_errors=True)
        finally:
            os.close(fd)


@contextlib.contextmanager
def add_to_output(out: str | os.PathLike):
    """Add files to an earlier adaptarm output (an animation of a run, say).

    The folder must match its manifest; each file is installed and recorded as by a sweep
    (:class:`ResumableFolder`), under the folder's lock, so it stays adaptarm's.

    Parameters
    ----------
    out : path
        The earlier output folder.

    Yields
    ------
    ResumableFolder
        Write with :meth:`ResumableFolder.write_with` or into :meth:`ResumableFolder.staged`.
    """
    with _resumable(out, "", None, False, extend=True) as folder:
        yield folder


def atomic_output_dir(out: str | os.PathLike, kind: str = "run"):
    """Staged :func:`output_folder` (kept for older callers)."""
    return output_folder(out, kind)


__all__ = [
    "OutputError",
    "read_input",
    "output_folder",
    "add_to_output",
    "check_output_dir",
    "ResumableFolder",
    "Manifest",
    "output_root",
    "check_new",
    "write_json",
    "write_text",
    "write_csv",
    "write_new",
    "MANIFEST",
    "LOCK",
]
