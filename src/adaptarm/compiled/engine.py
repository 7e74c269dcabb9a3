"""Python side of the compiled closed loop: which runs it applies to, packing a run into
arrays, binding the loop to a model's kernels, and turning the kernel's arrays into a
:class:`~adaptarm.simulation.result.Result`.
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

from ..control.adaptive import AdaptiveController
from ..errors import SimulationError
from ..models.base import RobotModel
from ..plants.analytic import AnalyticPlant
from ..simulation.result import Result
from ..simulation.sampled import sample_plan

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


def loop_module(kernels: KernelSet | str):
    """The compiled loop (module :mod:`adaptarm.compiled._loop`) bound to a kernel set.

    For the two-link kernels that is ``_loop`` itself. For any other module the source of
    ``_loop`` is written, with its ``KERNELS`` import line pointing at that module, to
    :func:`cache_dir` (only when it changed, so Numba's on-disk cache stays valid) and imported.
    """
    name = kernels.module if isinstance(kernels, KernelSet) else kernels
    with _LOCK:
        if name in _LOOPS:
            return _LOOPS[name]
        if name == _DEFAULT_KERNELS:
            mod = importlib.import_module("adaptarm.compiled._loop")
        else:
            from . import _loop

            src = inspect.getsource(_loop)
            marker = "from adaptarm.compiled.kernels_two_link import"
            lines = [
                f"from {name} import coriolis_matrix, gravity, mass_matrix, regressor  # KERNELS"
                if line.startswith(marker) else line
                for line in src.splitlines()
            ]
            text = "\n".join(lines) + "\n"
            digest = hashlib.sha1(text.encode()).hexdigest()[:12]
            modname = "adaptarm_loop_" + name.replace(".", "_") + "_" + digest
            folder = cache_dir()
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"{modname}.py"
            if not path.exists() or path.read_text() != text:
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text(text)
                os.replace(tmp, path)
            spec = importlib.util.spec_from_file_location(modname, path)
            mod = importlib.util.module_from_spec(spec)
            sys.modules[modname] = mod
            spec.loader.exec_module(mod)
        _LOOPS[name] = mod
        return mod


# ----------------------------------------------------------------------------- applicability
#: Keys of each scenario section that the compiled loop reproduces; any other key (a fault, a
#: robust modification, ...) sends the run to the SciPy path unless it is switched off.
SUPPORTED_KEYS = {
    "robot": {"model"},
    "plant": {"input_scaling", "initial_q", "initial_qd", "engine"},
    "controller": {"law", "input_scaling_estimate", "filter", "K", "Ki", "gamma",
                   "initial_parameters"},
    "trajectory": {"kind", "q0", "qf", "tf", "offset", "amplitude", "frequency"},
    "simulation": {"duration", "output_dt", "mode", "rate_hz", "substeps", "method", "rtol",
                   "atol", "engine"},
}
_OFF = (None, False, 0, 0.0, "none", "off", "")
#: what AdaptiveController.describe() reports that the kernels reproduce
_DESCRIBED = {"law", "A_hat", "filter", "K", "Ki", "Gamma", "P_hat0"}


def _is_off(v) -> bool:
    if isinstance(v, dict):
        if v.get("enabled") is False:
            return True
        for tag in ("kind", "type", "law"):
            if tag in v:
                return _is_off(v[tag])
        return all(_is_off(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return len(v) == 0
    return any(v is o or (type(v) is type(o) and v == o) for o in _OFF)


def unsupported_reason(plant, controller, scenario: dict | None = None) -> str | None:
    """Why the compiled loop cannot run this closed loop (None when it can)."""
    if type(plant) is not AnalyticPlant:
        return f"plant {type(plant).__name__} is not the analytic plant"
    if type(controller) is not AdaptiveController:
        return f"controller {type(controller).__name__} has no compiled kernel"
    desc = controller.describe()
    if desc.get("law") not in ("adaptive", "non-adaptive"):
        return f"controller law {desc.get('law')!r} has no compiled kernel"
    for key, value in desc.items():
        if key not in _DESCRIBED and not _is_off(value):
            return f"controller option {key!r} is not supported by the compiled loop"
    if kernels_for(plant.model) is None:
        return f"robot model {type(plant.model).__name__} has no compiled kernels"
    if kernels_for(controller.model) is None or type(controller.model) is not type(plant.model):
        return "the controller's model has no compiled kernels"
    if scenario is not None:
        for section, value in scenario.items():
            if section not in SUPPORTED_KEYS:
                if not _is_off(value):
                    return f"scenario section [{section}] is not supported by the compiled loop"
                continue
            for key, v in (value or {}).items():
                if key not in SUPPORTED_KEYS[section] and not _is_off(v):
                    return f"{section}.{key} is not supported by the compiled loop"
        if scenario.get("simulation", {}).get("mode", "sampled") != "sampled":
            return "the compiled loop is sampled-data only (simulation.mode = 'sampled')"
    return None


# ----------------------------------------------------------------------------------- packing
def controller_arrays(controller: AdaptiveController) -> dict[str, Any]:
    """The numbers of Eqs. (17), (18), (23) and of H(s) as contiguous arrays for the kernels."""
    f = controller.filter
    c = np.ascontiguousarray
    return dict(
        A_hat_inv=c(controller.A_hat_inv, dtype=float),
        K=c(controller.K, dtype=float),
        Ki=c(controller.Ki, dtype=float),
        gamma_mode=int(controller.gamma_mode),
        Gamma=c(controller.Gamma, dtype=float),
        c=c(f.c, dtype=float),
        A_f=c(f.A_f, dtype=float).reshape(f.order, f.order),
        B_f=c(f.B_f, dtype=float).reshape(f.order, controller.dof),
        C_f=c(f.C_f, dtype=float).reshape(controller.dof, f.order),
    )


def lyapunov_arrays(model: RobotModel, controller: AdaptiveController, A) -> dict[str, Any]:
    """Weights of V, Eq. (A1): A A_hat^-1 Ki, M(A A_hat^-1) and Q^-1 = (M(A A_hat^-1) Gamma)^-1.

    ``want_V`` is False without adaptation (V is then undefined, as in
    :func:`adaptarm.analysis.lyapunov.lyapunov`).
    """
    n, p = controller.dof, controller.n_parameters
    L = np.asarray(A, float) * controller.A_hat_inv
    ML = model.block_scaling(L)
    if not controller.adapt:
        return dict(want_V=False, LKi=np.zeros((n, n)), ML=ML, Q_inv=np.zeros((p, p)))
    Q = ML[:, None] * controller.Gamma
    return dict(want_V=True, LKi=np.ascontiguousarray(L[:, None] * controller.Ki), ML=ML,
                Q_inv=np.ascontiguousarray(np.linalg.inv(Q)))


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
    ctrl: dict[str, Any]
    lyap: dict[str, Any]

    @property
    def n_out(self) -> int:
        return self.n_samples // self.every + 1


def pack_run(plant, controller, trajectory, *, duration, rate_hz, output_dt, initial_q=None,
             initial_qd=None, substeps=4, true_model=None, ref=None) -> RunArrays:
    """Arrays of one run (raises SimulationError where the compiled loop does not apply).

    ``ref`` may pass the reference (q_d, q_d', q_d'') at the samples when already computed.
    """
    reason = unsupported_reason(plant, controller)
    if reason:
        raise SimulationError(f"compiled engine: {reason}")
    n = plant.dof
    if controller.dof != n or trajectory.dof != n:
        raise SimulationError(
            f"joint counts differ: plant {n}, controller {controller.dof}, trajectory {trajectory.dof}"
        )
    n_samples, every, h = sample_plan(duration, rate_hz, output_dt)
    ks = kernels_for(plant.model)
    if ref is None:
        ref = trajectory.sample(np.arange(n_samples + 1) * h)
    q0 = np.array(ref[0][0], float) if initial_q is None else np.array(initial_q, float)
    qd0 = np.zeros(n) if initial_qd is None else np.array(initial_qd, float)
    model = true_model if true_model is not None else plant.model
    return RunArrays(
        loop=loop_module(ks), q0=q0, qd0=qd0, x0=controller.initial_state(),
        ref=tuple(np.ascontiguousarray(a, dtype=float) for a in ref), h=h,
        n_samples=n_samples, every=every, substeps=int(substeps),
        plant_bps=np.array(sorted(float(b) for b in plant.breakpoints), dtype=float),
        P=np.ascontiguousarray(plant.model.parameters, dtype=float),
        geom=np.ascontiguousarray(ks.geometry(plant.model), dtype=float),
        A=np.ascontiguousarray(plant.input_scaling, dtype=float),
        ctrl=controller_arrays(controller),
        lyap=lyapunov_arrays(model, controller, plant.input_scaling),
    )


_STATUS = {1: "state became non-finite", 2: "inertia matrix D(q) lost positive definiteness"}


def simulate_compiled(plant, controller, trajectory, *, duration: float, rate_hz: float = 1000.0,
                      output_dt: float = 1e-3, initial_q=None, initial_qd=None,
                      substeps: int = 4, true_model: RobotModel | None = None,
                      scenario: dict | None = None) -> Result:
    """Sampled-data closed loop in compiled code; same semantics and Result as
    :func:`adaptarm.simulation.sampled.simulate_sampled`.

    Raises
    ------
    SimulationError
        If the compiled loop does not apply to these objects, or the state becomes non-finite.
    """
    from .. import __version__

    ra = pack_run(plant, controller, trajectory, duration=duration, rate_hz=rate_hz,
                  output_dt=output_dt, initial_q=initial_q, initial_qd=initial_qd,
                  substeps=substeps, true_model=true_model)
    n = plant.dof
    N = ra.n_out
    T = np.empty(N)
    Y = np.empty((N, 2 * n + controller.n_states))
    TAU = np.empty((N, n))
    E = np.empty((N, n))
    R = np.empty((N, n))
    V = np.empty(N)
    metrics = np.empty(4 * n + ra.loop.N_EXTRA_METRICS)
    x = ra.x0.copy()
    status, k_done, nfev = ra.loop.simulate_run(
        ra.q0, ra.qd0, x, *ra.ref, ra.h, ra.n_samples, ra.every, ra.substeps, ra.plant_bps, ra.P,
        ra.geom, ra.A, **ra.ctrl, **ra.lyap, store=True, T=T, Y=Y, TAU=TAU, E=E, R=R, V=V,
        metrics=metrics,
    )
    if status:
        raise SimulationError(f"{_STATUS[status]} at t = {k_done * ra.h:g} s")
    model = true_model if true_model is not None else plant.model
    idx = np.arange(N) * ra.every
    A = plant.input_scaling
    P = np.asarray(model.parameters, float)
    solver = {
        "mode": "sampled", "engine": "compiled", "rate_hz": rate_hz, "method": "RK4",
        "substeps": substeps, "nfev": int(nfev), "success": True,
        "message": "integration successful",
    }
    return Result(
        t=T, q=Y[:, :n], qd=Y[:, n:2 * n], q_d=ra.ref[0][idx], qd_d=ra.ref[1][idx],
        qdd_d=ra.ref[2][idx], e=E, r=R, tau=TAU, P_hat=Y[:, 2 * n:][:, controller.slice_P_hat],
        z=Y[:, 2 * n:][:, controller.slice_z], V=V, parameter_names=tuple(model.parameter_names),
        true_parameters=P, target_parameters=P * model.block_scaling(controller.A_hat / A),
        input_scaling=np.asarray(A, float), input_scaling_estimate=controller.A_hat,
        controller=controller.describe(), scenario=scenario, solver=solver, version=__version__,
    )


def choose_engine(scn, objs, fallback):
    """The sampled-mode engine a validated scenario asks for (``simulation.engine``).

    ``"auto"`` picks :func:`simulate_compiled` where :func:`unsupported_reason` finds nothing,
    otherwise ``fallback``; ``"scipy"`` always ``fallback``; ``"compiled"`` raises a
    ScenarioError naming the reason when the compiled loop does not apply.
    """
    from ..errors import ScenarioError

    choice = scn["simulation"].get("engine", "auto")
    if choice == "scipy":
        return fallback
    reason = unsupported_reason(objs.plant, objs.controller, scn.to_dict())
    if reason is None:
        return simulate_compiled
    if choice == "compiled":
        raise ScenarioError(f"simulation.engine: 'compiled' does not apply here: {reason}")
    return fallback
