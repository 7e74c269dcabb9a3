"""Python side of the compiled closed loop: the models' kernel sets, binding the loop to them,
packing a run into arrays (each object packs its own: ``law.arrays()``,
``law.lyapunov_weights``), and handing the kernel's arrays to the one Result builder. Which runs
it applies to is :func:`adaptarm.simulation.capability.supports`.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import SimulationError
from ..models.base import RobotModel
from ..simulation.result import Result, build_result
from ..simulation.sampled import sample_plan, sample_times
from ..simulation.summary import row_size

_DEFAULT_KERNELS = "adaptarm.compiled.kernels_two_link"


@dataclass(frozen=True)
class KernelSet:
    """Where a model's compiled kernels live and the structural constants they read.

    Attributes
    ----------
    module : str
        Importable module defining ``mass_matrix(q, P, geom, out)``,
        ``coriolis_matrix(q, qd, P, geom, out)``, ``gravity(q, P, geom, out)`` and
        ``regressor(q, qd, qr_d, qr_dd, geom, out)`` as Numba functions.
    geometry : callable
        ``geometry(model) -> ndarray``: the ``geom`` array (lengths, g, ...) of one model.
    """

    module: str
    geometry: Callable[[RobotModel], np.ndarray]


_KERNELS: dict[type, KernelSet] = {}


def register_kernels(model_type: type, module: str, geometry: Callable[[RobotModel], np.ndarray]):
    """Declare the compiled kernels of ``model_type`` (an analytic :class:`RobotModel`)."""
    _KERNELS[model_type] = KernelSet(module, geometry)


def kernels_for(model: RobotModel) -> KernelSet | None:
    """The kernel set of ``model``'s exact type, or None if it has none."""
    return _KERNELS.get(type(model))


def _register_builtin():
    from ..models.two_link import TwoLinkPlanar

    from ..models.planar_chain import PlanarChain

    register_kernels(TwoLinkPlanar, _DEFAULT_KERNELS, lambda model: np.zeros(0))
    register_kernels(PlanarChain, "adaptarm.compiled.kernels_planar_chain",
                     lambda model: np.asarray(model.geometry, float))


_register_builtin()

# ------------------------------------------------------------------- binding loop to kernels
_LOOPS: dict[str, Any] = {}
_LOCK = threading.Lock()


def cache_dir() -> Path:
    """Folder for generated loop modules (``ADAPTARM_CACHE_DIR``, default ~/.cache/adaptarm)."""
    root = os.environ.get("ADAPTARM_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "adaptarm"
    )
    return Path(root) / "loops"


def _adaptarm_imports(path: Path) -> list[str]:
    """The adaptarm modules one source file imports (absolute and relative, at any depth)."""
    import ast

    tree = ast.parse(path.read_text())
    pkg = None
    rel = path.resolve().relative_to(Path(__file__).resolve().parents[2])  # under src/
    parts = list(rel.with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    else:
        pkg = parts[:-1]
    pkg = parts if pkg is None else pkg
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.split(".")[0] == "adaptarm"]
        elif isinstance(node, ast.ImportFrom):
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


def _module_file(name: str) -> Path | None:
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def kernel_sources(kernel_module: str) -> list[Path]:
    """Every source the loop bound to ``kernel_module`` depends on: the loop template, the
    kernel module, and the adaptarm modules they import, transitively (and nothing else)."""
    from . import _loop

    todo = [Path(_loop.__file__), _module_file(kernel_module)]
    seen: dict[Path, None] = {}
    while todo:
        f = todo.pop()
        if f is None or f in seen:
            continue
        seen[f] = None
        todo += [_module_file(m) for m in _adaptarm_imports(f)]
    root = Path(__file__).resolve().parents[2]
    return sorted(seen, key=lambda f: str(f.resolve().relative_to(root))
                  if f.resolve().is_relative_to(root) else str(f))


def _source_digest(kernel_module: str) -> str:
    """Hash of exactly the sources the loop bound to ``kernel_module`` depends on
    (:func:`kernel_sources`)."""
    h = hashlib.sha1()
    for f in kernel_sources(kernel_module):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _remove_stale(folder: Path, prefix: str, keep: str) -> None:
    """Delete generated loop files of one kernel set other than ``keep`` (older digests), with
    their Numba cache entries."""
    for old in folder.glob(f"{prefix}*.py"):
        if old.stem == keep or not old.stem[len(prefix):].isalnum():
            continue
        for f in [old, *(folder / "__pycache__").glob(f"{old.stem}.*")]:
            try:
                f.unlink()
            except OSError:
                pass


def loop_module(kernels: KernelSet | str):
    """The compiled loop (source :mod:`adaptarm.compiled._loop`) bound to a kernel set.

    The source of ``_loop``, with its ``KERNELS`` import line pointing at the kernel module, is
    written to :func:`cache_dir` under a name hashing every source it depends on (written only
    when absent, so Numba's on-disk cache stays valid) and imported.
    """
    name = kernels.module if isinstance(kernels, KernelSet) else kernels
    with _LOCK:
        if name in _LOOPS:
            return _LOOPS[name]
        from . import _loop

        src = inspect.getsource(_loop)
        marker = "from adaptarm.compiled.kernels_two_link import"
        lines = [
            f"from {name} import coriolis_matrix, gravity, mass_matrix, regressor  # KERNELS"
            if line.startswith(marker) else line
            for line in src.splitlines()
        ]
        digest = _source_digest(name)
        text = f"# generated by adaptarm.compiled.engine.loop_module; sources {digest}\n"
        text += "\n".join(lines) + "\n"
        prefix = "adaptarm_loop_" + name.replace(".", "_") + "_"
        modname = prefix + digest
        folder = cache_dir()
        try:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"{modname}.py"
            if not path.exists() or path.read_text() != text:
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text(text)
                os.replace(tmp, path)
            _remove_stale(folder, prefix, modname)
        except OSError as exc:
            raise SimulationError(
                f"compiled engine: cache folder {folder} is not writable ({exc}); set "
                f"ADAPTARM_CACHE_DIR"
            ) from None
        spec = importlib.util.spec_from_file_location(modname, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[modname] = mod
        spec.loader.exec_module(mod)
        _LOOPS[name] = mod
        return mod


# ----------------------------------------------------------------------------------- packing
def lyapunov_arrays(model: RobotModel, controller, A) -> dict[str, Any]:
    """Weights of V, Eq. (A1), for the loop, from the law's ``lyapunov_weights`` (``want_V``
    False where V is undefined)."""
    n, p = controller.dof, controller.n_parameters
    w = controller.lyapunov_weights(model, A)
    if w is None:
        return dict(want_V=False, LKi=np.zeros((n, n)), ML=np.zeros(p), Q_inv=np.zeros((p, p)))
    LKi, ML, Q_inv = w
    return dict(want_V=True, LKi=LKi, ML=ML, Q_inv=Q_inv)


@dataclass
class RunArrays:
    """One closed loop as the compiled kernels see it."""

    loop: Any
    q0: np.ndarray
    qd0: np.ndarray
    x0: np.ndarray
    ref: tuple[np.ndarray, np.ndarray, np.ndarray]
    h: float
    n_samples: int
    every: int
    substeps: int
    plant_bps: np.ndarray
    P: np.ndarray
    geom: np.ndarray
    A: np.ndarray
    law: Any
    lyap: dict[str, Any]
    plant: Any = None
    sensor: Any = None

    @property
    def n_out(self) -> int:
        return self.n_samples // self.every + 1

    @property
    def plain(self) -> bool:
        """The analytic plant of Eq. (4) with exact measurements: no actuator fault, friction,
        armature or sensor (what a batch runs; ``P`` and ``A`` then say all of the plant)."""
        pa = self.plant
        return (not self.sensor.enabled and pa.a_kind == 0 and pa.d_kind == 0
                and pa.torque_limit.size == 0 and not pa.friction)


def pack_run(plant, controller, trajectory, *, duration, rate_hz, output_dt, initial_q=None,
             initial_qd=None, substeps=4, true_model=None, ref=None, sensor=None) -> RunArrays:
    """Arrays of one run (raises SimulationError where the compiled loop does not apply).

    ``ref`` may pass the reference (q_d, q_d', q_d'') at the samples when already computed.
    """
    from ..simulation.capability import supports

    n = plant.dof
    if controller.dof != n or trajectory.dof != n:
        raise SimulationError(
            f"joint counts differ: plant {n}, controller {controller.dof}, trajectory {trajectory.dof}"
        )
    reason = supports(plant, controller, sensor)
    if reason:
        raise SimulationError(f"compiled engine: {reason}")
    n_samples, every, h = sample_plan(duration, rate_hz, output_dt)
    rigid = plant.kernel_model
    ks = kernels_for(rigid)
    if ref is None:
        ref = trajectory.sample(sample_times(n_samples, h))
    q0 = np.array(ref[0][0], float) if initial_q is None else np.array(initial_q, float)
    qd0 = np.zeros(n) if initial_qd is None else np.array(initial_qd, float)
    model = true_model if true_model is not None else plant.model
    if model.n_parameters != controller.n_parameters:
        raise SimulationError(
            f"compiled engine: the true model has {model.n_parameters} parameters and the "
            f"controller {controller.n_parameters}; pass true_model in the controller's layout"
        )
    from ..models.friction import WithFriction
    from ..plants.kernels import no_sensor

    fric = isinstance(model, WithFriction)
    lyap = lyapunov_arrays(model, controller, plant.input_scaling)
    lyap.update(  # the true D(q) of V: the rigid model's kernel, plus the armature
        D_P=np.ascontiguousarray((model.base if fric else model).parameters, dtype=float),
        D_armature=np.array(model.armature if fric else np.zeros(n), dtype=float),
    )
    return RunArrays(
        loop=loop_module(ks), q0=q0, qd0=qd0, x0=controller.initial_state(),
        ref=tuple(np.ascontiguousarray(a, dtype=float) for a in ref), h=h,
        n_samples=n_samples, every=every, substeps=int(substeps),
        plant_bps=np.array(sorted(float(b) for b in plant.breakpoints), dtype=float),
        P=np.ascontiguousarray(model.parameters, dtype=float),
        geom=np.ascontiguousarray(ks.geometry(rigid), dtype=float),
        A=np.ascontiguousarray(plant.input_scaling, dtype=float),
        law=controller.arrays(),
        lyap=lyap,
        plant=plant.arrays(),
        sensor=no_sensor(n) if sensor is None else sensor.arrays(n_samples),
    )


STATUS = {1: "the closed loop diverged: the state became non-finite",
          2: "the closed loop diverged: the inertia matrix D(q) lost positive definiteness"}
_STATUS = STATUS


def simulate_compiled(plant, controller, trajectory, *, duration: float, rate_hz: float = 1000.0,
                      output_dt: float = 1e-3, initial_q=None, initial_qd=None,
                      substeps: int = 4, true_model: RobotModel | None = None,
                      scenario: dict | None = None, sensor=None) -> Result:
    """Sampled-data closed loop in compiled code; same semantics and Result as
    :func:`adaptarm.simulation.sampled.simulate_sampled`.

    Raises
    ------
    SimulationError
        If the compiled loop does not apply to these objects (the message names why), or the
        state becomes non-finite.
    """
    from .._version import __version__

    ra = pack_run(plant, controller, trajectory, duration=duration, rate_hz=rate_hz,
                  output_dt=output_dt, initial_q=initial_q, initial_qd=initial_qd,
                  substeps=substeps, true_model=true_model, sensor=sensor)
    n = plant.dof
    N = ra.n_out
    T = np.empty(N)
    Y = np.empty((N, 2 * n + controller.n_states))
    TAU = np.empty((N, n))
    E = np.empty((N, n))
    R = np.empty((N, n))
    V = np.empty(N)
    QM = np.empty((N, 2 * n)) if sensor is not None else np.empty((0, 0))
    metrics = np.empty(row_size(n))
    x = ra.x0.copy()
    status, k_done, nfev = ra.loop.simulate_run(
        ra.q0, ra.qd0, x, *ra.ref, ra.h, ra.n_samples, ra.every, ra.substeps, ra.plant_bps,
        ra.geom, ra.plant, ra.sensor, ra.law, P=ra.P, **ra.lyap, store=True, T=T, Y=Y,
        TAU=TAU, E=E, R=R, V=V, QM=QM, metrics=metrics,
    )
    if status:
        raise SimulationError(f"{STATUS[status]} at t = {k_done * ra.h:g} s")
    idx = np.arange(N) * ra.every
    solver = {
        "mode": "sampled", "engine": "compiled", "rate_hz": rate_hz, "method": "RK4",
        "substeps": substeps, "nfev": int(nfev), "success": True,
        "message": "integration successful",
    }
    if sensor is not None:
        solver["sensor"] = sensor.describe()
    return build_result(
        t=T, q=Y[:, :n], qd=Y[:, n:2 * n], X=Y[:, 2 * n:],
        ref=tuple(a[idx] for a in ra.ref), e=E, r=R, tau=TAU, V=V, plant=plant,
        controller=controller, true_model=true_model, scenario=scenario, solver=solver,
        version=__version__,
        extra=None if sensor is None else {"q_measured": QM[:, :n], "qd_measured": QM[:, n:]},
    )


#: values of ``simulation.engine`` for sampled runs
ENGINES = ("auto", "compiled", "python")


def choose_engine(scn, objs, fallback):
    """The sampled-mode engine a validated scenario asks for (``simulation.engine``).

    ``"auto"`` picks :func:`simulate_compiled` where
    :func:`adaptarm.simulation.capability.supports` finds nothing, otherwise ``fallback``;
    ``"python"`` always ``fallback``; ``"compiled"`` raises a ScenarioError naming the reason
    when the compiled loop does not apply.
    """
    from ..errors import ScenarioError
    from ..simulation.capability import supports

    choice = scn["simulation"].get("engine", "auto")
    if choice == "python":
        return fallback
    from ..scenario import build_sensor

    reason = supports(objs.plant, objs.controller, build_sensor(scn),
                      mode=scn["simulation"]["mode"])
    if reason is None:
        return simulate_compiled
    if choice == "compiled":
        raise ScenarioError(f"simulation.engine: 'compiled' does not apply here: {reason}")
    return fallback
