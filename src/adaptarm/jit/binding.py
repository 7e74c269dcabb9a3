"""Binding compiled templates to a model's kernel set, and the disk cache they compile into.

A *template* is a module written once against the two-link kernels (its import line marked
``# KERNELS``); :func:`bind` writes a copy of its source with its marked lines replaced into
:func:`cache_dir`, under a name that hashes every source the copy depends on
(:func:`kernel_sources`), and imports it. Each kernel set and each version of the equations so
gets its own on-disk Numba cache: a second process pays no compilation, and an edited kernel is
never served from a stale cache (Numba keys a cached function on its own file only, not on the
files of the kernels it inlines).

The templates are the controller's step (:mod:`adaptarm.control._step`, bound by
:func:`adaptarm.control.compiled.step_module`), the closed loop of the simulator
(:mod:`adaptarm.simulation.compiled._loop`, bound by
:func:`adaptarm.simulation.compiled.engine.loop_module`, which imports the bound step) and the
friction columns over a base model's kernels (:mod:`adaptarm.models.kernels_friction`).
:func:`first_call` serialises the first compilation of a bound function across processes.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import importlib
import importlib.util
import inspect
import json
import math
import os
import re
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType

from ..errors import SimulationError
from ..models.kernels import KernelSet

fcntl: ModuleType | None  # POSIX: the cross-process compile lock of first_call
try:
    fcntl = importlib.import_module("fcntl")
except ImportError:  # pragma: no cover - Windows: no lock
    fcntl = None

#: the marks of a template's import lines that :func:`bind` replaces (``KERNELS``: the model's
#: kernel set; ``BASE``: the base set under friction columns; ``STEP``: the bound controller
#: step, which the digest follows through its unbound template and by its line, whose module
#: name carries the step's own digest (its law slot's among it); ``LAW``: the law slot, a
#: generated module whose name carries its digest, in the copy's digest by its line)
MARKS = ("KERNELS", "BASE", "STEP", "LAW")
#: marks whose unbound import is not followed when digesting (the replacement's module is the
#: kernel module, hashed on its own, or a law slot, whose name carries its digest: the lines
#: that replace the marked ones enter the copy's digest)
_NOT_FOLLOWED = ("# KERNELS", "# BASE", "# LAW")

_LOCK = threading.RLock()
_BOUND: dict[tuple[str, str, str], ModuleType] = {}
_SRC = Path(__file__).resolve().parents[2]  # src/


def cache_dir() -> Path:
    """Folder for generated modules (``ADAPTARM_CACHE_DIR``, default ~/.cache/adaptarm)."""
    root = os.environ.get("ADAPTARM_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "adaptarm"
    )
    return Path(root) / "loops"


#: path -> (stamp, imports): :func:`_adaptarm_imports` of this process and the ones before it
#: (``imports.json`` in :func:`cache_dir`), loaded at its first use; the stamp is the file's
#: modification and change times, size and inode (a file written anew, as an install or a
#: checkout writes it, has a new change time whatever its modification time says)
_IMPORTS: dict[str, tuple[list[int], list[str]]] | None = None
#: files parsed since the remembered imports were last written
_IMPORTS_NEW: set[str] = set()


def _adaptarm_imports(path: Path) -> list[str]:
    """The adaptarm modules one source file imports (absolute and relative, at any depth),
    remembered across processes for the file's stamp (parsing the sources of a loop's digest
    took about 0.1 s of every process that runs one)."""
    global _IMPORTS
    if _IMPORTS is None:
        _IMPORTS = _load_imports()
    try:
        st = path.stat()
    except OSError:
        return _parse_imports(path)
    key = str(path.resolve())
    stamp = [st.st_mtime_ns, st.st_ctime_ns, st.st_size, st.st_ino]
    known = _IMPORTS.get(key)
    if known is not None and known[0] == stamp:
        return list(known[1])
    out = _parse_imports(path)
    _IMPORTS[key] = (stamp, out)
    _IMPORTS_NEW.add(key)
    return list(out)


def _save_imports() -> None:
    """Write the remembered imports (atomically; a read-only cache: not at all)."""
    if _IMPORTS is None:
        return
    _IMPORTS_NEW.clear()
    _write_json(_imports_file(), dict(_IMPORTS))  # (a copy: another thread may add)


def _read_json(path: Path) -> dict:
    """The JSON object in ``path`` (an unreadable or malformed file, or not an object: {})."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write_json(path: Path, data: dict) -> None:
    """Write ``data`` as JSON into ``path`` atomically (a read-only cache folder: not at all)."""
    tmp = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(data, indent=0, sort_keys=True))
        os.replace(tmp, path)
    except OSError:  # (a full disk, or a folder in the file's place): no file left behind
        with contextlib.suppress(OSError):
            tmp.unlink()


def _imports_file() -> Path:
    return cache_dir() / "imports.json"


def _load_imports() -> dict[str, tuple[list[int], list[str]]]:
    """The remembered imports of :func:`_adaptarm_imports` (an unreadable or malformed file:
    none)."""
    out = {}
    for k, v in _read_json(_imports_file()).items():
        if (
            isinstance(v, list)
            and len(v) == 2
            and isinstance(v[0], list)
            and all(type(x) is int for x in v[0])
            and isinstance(v[1], list)
            and all(isinstance(m, str) for m in v[1])
        ):
            out[k] = (v[0], v[1])
    return out


def _parse_imports(path: Path) -> list[str]:
    """:func:`_adaptarm_imports` read from the source itself."""
    text = path.read_text()
    tree = ast.parse(text)
    lines = text.splitlines()
    if path.resolve().is_relative_to(_SRC):
        parts = list(path.resolve().relative_to(_SRC).with_suffix("").parts)
        pkg = parts[:-1] if parts[-1] != "__init__" else parts
    else:  # a generated module: top level, absolute imports only
        pkg = []
    out = []
    for node in _statements(tree.body):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.split(".")[0] == "adaptarm"]
        elif isinstance(node, ast.ImportFrom):
            if lines[node.lineno - 1].rstrip().endswith(_NOT_FOLLOWED):
                continue  # a template's placeholder, replaced when it is bound
            if node.level:
                base = pkg[: len(pkg) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] == "adaptarm":
                out.append(mod)
                # "from adaptarm.x import y" may name a submodule y
                out += [f"{mod}.{a.name}" for a in node.names]
    return out


def _statements(body: list[ast.stmt]):
    """Every statement of ``body`` and of the statements' own bodies, at any depth (where an
    import can stand: not inside an expression), without visiting the expressions."""
    for node in body:
        yield node
        for field in ("body", "orelse", "finalbody"):
            sub = getattr(node, field, None)
            if type(sub) is list:
                yield from _statements(sub)
        for part in [*getattr(node, "handlers", ()), *getattr(node, "cases", ())]:  # except, case
            yield from _statements(part.body)


def _module_file(name: str) -> Path | None:
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def kernel_sources(kernel_module: str, template: ModuleType) -> list[Path]:
    """Every source ``template`` bound to ``kernel_module`` depends on: the template, the
    kernel module, and the adaptarm modules they import, transitively (and nothing else)."""
    assert template.__file__ is not None  # a template is a source module
    return source_closure([Path(template.__file__), _module_file(kernel_module)])


def source_closure(files) -> list[Path]:
    """The source files ``files`` (None entries skipped) and the adaptarm modules they
    import, transitively (and nothing else), in a fixed order."""
    todo = list(files)
    seen: dict[Path, None] = {}
    while todo:
        f = todo.pop()
        if f is None or f in seen:
            continue
        seen[f] = None
        todo += [_module_file(m) for m in _adaptarm_imports(f)]
    if _IMPORTS_NEW:
        _save_imports()
    return sorted(
        seen,
        key=lambda f: (
            str(f.resolve().relative_to(_SRC)) if f.resolve().is_relative_to(_SRC) else str(f)
        ),
    )


def source_digest(kernel_module: str, template: ModuleType) -> str:
    """Hash of exactly the sources ``template`` bound to ``kernel_module`` depends on
    (:func:`kernel_sources`)."""
    return files_digest(kernel_sources(kernel_module, template))


def files_digest(files) -> str:
    """Hash of the names and bytes of the source files ``files``, in their order."""
    h = hashlib.sha1()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


#: generated versions of one template and kernel set kept besides the one in use (the most
#: recently used): two installs of adaptarm, or two checkouts, that share a cache folder then
#: each keep their compiled loops instead of deleting each other's at every run
KEEP_VERSIONS = 2


def _remove_stale(folder: Path, prefix: str, keep: str) -> None:
    """Delete generated files of one template and kernel set other than ``keep`` and the
    :data:`KEEP_VERSIONS` used most recently (by their modification time: :func:`install`
    touches a ``.used`` file beside each version it imports), with their Numba cache
    entries."""
    others = []
    for old in folder.glob(f"{prefix}*.py"):
        if old.stem == keep or not old.stem[len(prefix) :].isalnum():
            continue
        used = old.with_suffix(".used")
        try:
            others.append((used.stat().st_mtime if used.exists() else old.stat().st_mtime, old))
        except OSError:  # (removed meanwhile by another process)
            continue
    others.sort(reverse=True)
    for _, old in others[KEEP_VERSIONS:]:
        for f in [
            old,
            old.with_suffix(".used"),
            *folder.glob(f"{old.stem}.*.lock"),
            *(folder / "__pycache__").glob(f"{old.stem}.*"),
        ]:
            try:
                f.unlink()
            except OSError:
                pass


#: what :func:`first_call` gives once a function has a compiled signature: no lock
_NO_LOCK = contextlib.nullcontext()


def first_call(module, dispatcher, *, announce: tuple[str, str] | None = None):
    """A context for the first call of a compiled function of a generated ``module`` in this
    process: it holds the function's lock file (``<module>.<function>.lock`` beside it), so
    that processes starting together on a cold cache (a process pool's workers, a parallel
    test run) compile each function once, the others then loading it from Numba's disk cache.
    Once the function has a compiled signature here, nothing is locked (a context that does
    nothing, without a generator per call).

    ``announce`` (what compiles, for what): once the lock is held, a function with no compiled
    cache yet is said on stderr, with its own last compile time here (:func:`_announce_function`),
    and that time is kept; a module's own announcement (:func:`install`) is for its loop."""
    if dispatcher.overloads or fcntl is None:
        return _NO_LOCK
    return _compile_lock(module, dispatcher, announce)


@contextlib.contextmanager
def _compile_lock(module, dispatcher, announce=None):
    """The lock file of :func:`first_call`, held while the body runs."""
    function = dispatcher.py_func.__name__
    try:
        fh = open(Path(module.__file__).with_suffix(f".{function}.lock"), "a")
    except OSError:  # a read-only cache folder: no lock, compile as before
        yield
        return
    with fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            # (checked with the lock held: a process that compiled it meanwhile left a cache)
            compiles = announce is not None and not compiled_before(module, function)
            if compiles:
                _announce_function(module, function, *announce)
            t0 = time.perf_counter()
            yield
            took = time.perf_counter() - t0
            if compiles and dispatcher.overloads:
                _record_compile(f"{module.__name__}.{function}", took)
            elif took > _COMPILED_AFTER and dispatcher.overloads:
                _record_compile(module.__name__, took)
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


#: how long a compile of a function that another process is compiling waits for it (and then
#: loads it from Numba's disk cache) before it compiles the function here all the same, s
SHARED_WAIT_S = 30.0
#: seconds between two tries of a shared function's lock
_SHARED_POLL_S = 0.02


def compile_shared(module, dispatcher) -> None:
    """Have each compile of ``dispatcher``, a compiled function of the generated ``module``,
    hold the function's lock file (``<module>.<function>.lock``, as :func:`first_call`), the
    compiles that another function's compile reaches too (the loop's type inference reaching
    the controller step it calls): a process that reaches it while another process compiles it
    (the second process of a first run, :mod:`adaptarm.jit.prewarm`) waits for that compile and
    loads it from Numba's disk cache instead of compiling it again. The wait is bounded
    (:data:`SHARED_WAIT_S`; then it compiles here), and it holds Numba's own compiler lock
    first, so that two threads of one process cannot each hold one of the two. Once per
    dispatcher; a function that has a compiled signature is compiled for a new one under the
    same lock."""
    if fcntl is None or "compile" in vars(dispatcher):
        return
    from numba.core.compiler_lock import global_compiler_lock

    own = dispatcher.compile
    path = Path(module.__file__).with_suffix(f".{dispatcher.py_func.__name__}.lock")

    def compile(sig):
        with global_compiler_lock, _shared_lock(path):
            return own(sig)

    dispatcher.compile = compile


@contextlib.contextmanager
def _shared_lock(path: Path):
    """The lock file ``path`` held while the body runs, waited for at most
    :data:`SHARED_WAIT_S` (the body then runs without it); none where it cannot be opened."""
    try:
        fh = open(path, "a")
    except OSError:  # a read-only cache folder: no lock
        yield
        return
    assert fcntl is not None  # (compile_shared wraps nothing without it)
    with fh:
        held = False
        deadline = time.monotonic() + SHARED_WAIT_S
        while True:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                held = True
                break
            except OSError:
                if time.monotonic() >= deadline:
                    break
                time.sleep(_SHARED_POLL_S)
        try:
            yield
        finally:
            if held:
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


#: a function whose last compile here took less than this is compiled without a word
_SAY_AFTER = 1.0

#: what the first announcement of one function says of its length, with no compile of it here
FIRST_FUNCTION_COMPILE = "at most about 10 s, once"


def _announce_function(module, function: str, what: str, target: str) -> None:
    """Say on stderr that ``function`` of ``module`` compiles (``what``, for ``target``), with
    the last compile of it here; nothing when that took under :data:`_SAY_AFTER`."""
    own = _compile_times().get(_stable(module.__name__) + "." + function)
    if own is not None and own < _SAY_AFTER:
        return
    estimate = (
        FIRST_FUNCTION_COMPILE if own is None else f"the last compile of it here took {own:.0f} s"
    )
    print(
        f"adaptarm: compiling {what} for {target} (first run with these sources: {estimate}; "
        f"cached in {cache_dir()})",
        file=sys.stderr,
        flush=True,
    )


#: a first call longer than this compiled (a load from Numba's disk cache takes milliseconds)
_COMPILED_AFTER = 2.0


def _compile_times_file() -> Path:
    return cache_dir() / "compile-seconds.json"


def _compile_times() -> dict[str, float]:
    return {
        k: float(v)
        for k, v in _read_json(_compile_times_file()).items()
        if isinstance(v, (int, float)) and math.isfinite(v) and v > 0
    }


def _record_compile(module: str, seconds: float) -> None:
    """Keep how long the first call of a generated module's function took here, compile
    included (what the next announcement of its family quotes), written atomically."""
    times = _compile_times()
    times[_stable(module)] = round(seconds, 1)
    _write_json(_compile_times_file(), times)


def _compile_estimate(module: str) -> str:
    """What the announcement says of the compile's length: its family's last compile here,
    else the longest of another family's known here (a generated module's compile, not one
    function's, and of a second or more: a function's own compile of a fraction of a second
    says nothing of a loop's), else a rough figure (:data:`FIRST_COMPILE`)."""
    times = _compile_times()
    own = times.get(_stable(module))
    if own is not None:
        return f"the last compile of it here took {own:.0f} s"
    # (a function's record is kept under its module's name and ".function")
    longest = max((v for k, v in times.items() if "." not in k), default=0.0)
    if longest >= _SAY_AFTER:
        return f"compiles here took up to {longest:.0f} s"
    return FIRST_COMPILE


#: what the first announcement on a new machine says of a compile's length: the first runs of
#: the benchmarks' kernel sets compile for 6 to 28 s on the 2-core machines measured
FIRST_COMPILE = "about 5 to 30 s, once"


def _stable(name: str) -> str:
    """A kernel module's name without the digest of a generated module (so that a newer
    digest replaces the older files); a function's key keeps its ``.function``."""
    return re.sub(r"_[0-9a-f]{16}(?=$|\.)", "", name)


def generate(
    template: ModuleType,
    lines: Mapping[str, str],
    prefix: str,
    kernel_module: str,
    *,
    announce: str | None = None,
) -> ModuleType:
    """Write ``template``'s source with its marked import lines replaced into the cache folder
    under ``prefix`` + the digest of its sources (stale digests of the same prefix removed),
    and import it.

    Parameters
    ----------
    template : module
        The template (its source is read with :func:`inspect.getsource`).
    lines : mapping
        Mark (one of :data:`MARKS`) -> the import line that replaces the template's line
        ending in ``# MARK``, or a module name: the same names imported from that module.
    prefix : str
        The generated module's name before its digest.
    kernel_module : str
        The kernel module the copy is bound to (its sources enter the digest).
    announce : str, optional
        What is compiling, said once on stderr when Numba has no cache of the module yet.
    """
    src = inspect.getsource(template)
    out_lines = []
    for line in src.splitlines():
        for mark, new in lines.items():
            if line.rstrip().endswith(f"# {mark}"):
                if not new.startswith(("from ", "import ")):  # a module: the same names
                    names = line.split(" import ", 1)[1].rsplit("#", 1)[0].strip()
                    new = f"from {new} import {names}"
                line = f"{new}  # {mark}"
                break
        out_lines.append(line)
    digest = source_digest(kernel_module, template)
    for mark in ("LAW", "STEP"):
        # a generated module's line (the law slot, the bound step): its name carries its own
        # digest, which so enters this one's (an edited law renames the step and the loop)
        if mark in lines:
            digest = hashlib.sha1((digest + lines[mark]).encode()).hexdigest()[:16]
    text = f"# generated by adaptarm.jit.binding from {template.__name__}; sources {digest}\n"
    text += "\n".join(out_lines) + "\n"
    return install(prefix + digest, text, prefix, announce=announce and (announce, kernel_module))


def install(modname: str, text: str, prefix: str, *, announce=None) -> ModuleType:
    """Write the generated source ``text`` as module ``modname`` into :func:`cache_dir`
    (only when absent or different, so Numba's disk cache stays valid; older files of the same
    ``prefix`` removed) and import it (once per process).

    Parameters
    ----------
    modname : str
        The module's name: ``prefix`` + a digest of what it depends on.
    text : str
        Its source.
    prefix : str
        The name of its family of generated files (the stale ones are removed).
    announce : tuple of (str, str), optional
        (what compiles, for what): said once on stderr when Numba has no cache of it yet.
    """
    if modname in sys.modules:
        return sys.modules[modname]
    from .compile_changes import install_before_compiling

    install_before_compiling()  # before anything of it compiles
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{modname}.py"
        if not path.exists() or path.read_text() != text:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
        # used now (kept before older versions, _remove_stale): a file of its own says so, as
        # the module's own time stamp is part of Numba's cache key; a folder that cannot take
        # it (read-only, filled beforehand) still serves the module
        try:
            path.with_suffix(".used").touch()
        except OSError:
            pass
        _remove_stale(folder, prefix, modname)
    except OSError as exc:
        raise SimulationError(
            f"compiled engine: cache folder {folder} is not writable ({exc}); set "
            f"ADAPTARM_CACHE_DIR"
        ) from None
    spec = importlib.util.spec_from_file_location(modname, path)
    assert spec is not None and spec.loader is not None  # a .py file: a source loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod
    spec.loader.exec_module(mod)  # defines its compiled functions; none compiles yet
    if announce and not compiled_before(mod):
        what, target = announce
        _FIRST.add(modname)
        print(
            f"adaptarm: compiling {what} for {target} (first run with these "
            f"sources: {_compile_estimate(modname)}; cached in {folder})",
            file=sys.stderr,
            flush=True,
        )
    return mod


#: the generated modules that :func:`install` found with no compiled cache (announced)
_FIRST: set[str] = set()


def compiled_before(mod: ModuleType, function: str | None = None) -> bool:
    """Whether Numba's disk cache holds a compiled function of the generated module ``mod``
    (``function``: that one, by its name): whether something of it was compiled on this
    machine before."""
    pattern = f"{mod.__name__}.{'*' if function is None else function + '-*'}.nbi"
    return any(any(index.glob(pattern)) for index in _index_folders(mod, cache_dir()))


def compiles_first(mod: ModuleType) -> bool:
    """Whether the generated module ``mod`` had no compiled cache when this process installed
    it (its first compile on this machine); True once, then False."""
    with _LOCK:
        if mod.__name__ in _FIRST:
            _FIRST.discard(mod.__name__)
            return True
    return False


def _index_folders(mod: ModuleType, folder: Path) -> list[Path]:
    """Where Numba keeps the disk cache of the generated module ``mod``'s compiled functions:
    the folders its dispatchers' caches name (``NUMBA_CACHE_DIR`` moves them), else
    ``__pycache__`` beside the module, Numba's default."""
    found = {
        Path(p)
        for obj in vars(mod).values()
        if isinstance(p := getattr(getattr(obj, "_cache", None), "_cache_path", None), str)
    }
    return sorted(found) or [folder / "__pycache__"]


#: the import line of a template bound to the two-link kernels
_TWO_LINK = "from adaptarm.models.kernels_two_link import"


def kernel_module(kernels: KernelSet | str) -> str:
    """The module name of a kernel set's kernels: its own, or for a set of friction columns
    over a base set the generated :mod:`adaptarm.models.kernels_friction` bound to the base."""
    if isinstance(kernels, str):
        return kernels
    if kernels.base is None:
        return kernels.module
    from ..models import kernels_friction

    with _LOCK:
        mod = generate(
            kernels_friction,
            {
                "BASE": f"from {kernels.base} import coriolis_matrix as base_coriolis, gravity as "
                "base_gravity, mass_matrix as base_mass, regressor as base_regressor"
            },
            "adaptarm_kernels_friction_" + kernels.base.replace(".", "_") + "_",
            kernels.base,
        )
    return mod.__name__


def bind(
    template: ModuleType,
    kernels: KernelSet | str,
    name: str,
    *,
    extra: Mapping[str, str] | None = None,
    announce: str | None = None,
    tag: str = "",
) -> ModuleType:
    """``template`` bound to a kernel set (once per process): its ``# KERNELS`` line imports
    the set's ``coriolis_matrix, friction, gravity, mass_matrix, regressor``, and each mark of
    ``extra`` gets its line.

    Parameters
    ----------
    template : module
        The template.
    kernels : KernelSet or str
        The kernel set (or its module's name).
    name : str
        A short name of the template for the generated module (``adaptarm_<name>_...``).
    extra : mapping, optional
        Further marks and their import lines (``STEP``: the bound controller step).
    announce : str, optional
        See :func:`generate`.
    tag : str
        What else the copy is bound to, in its name and its key (a user law's slot module:
        ``law_<name>_<digest>``; empty for the built-in laws).
    """
    key_module = kernels.module if isinstance(kernels, KernelSet) else kernels
    with _LOCK:
        got = _BOUND.get((name, key_module, tag))
        if got is not None:
            return got
        mod_name = kernel_module(kernels)
        lines = {
            "KERNELS": f"from {mod_name} import coriolis_matrix, friction, gravity, "
            "mass_matrix, regressor"
        }
        lines.update(extra or {})
        mod = generate(
            template,
            lines,
            f"adaptarm_{name}_"
            + (f"{tag}_" if tag else "")
            + _stable(mod_name).replace(".", "_")
            + "_",
            mod_name,
            announce=announce,
        )
        _BOUND[(name, key_module, tag)] = mod
        return mod


__all__ = [
    "cache_dir",
    "kernel_sources",
    "source_digest",
    "first_call",
    "generate",
    "install",
    "kernel_module",
    "bind",
    "MARKS",
]
