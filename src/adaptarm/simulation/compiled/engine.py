"""Python side of the compiled closed loop: the models' kernel sets, binding the loop to them,
packing a run into arrays (each object packs its own: ``law.arrays()``,
``law.lyapunov_weights``), and handing the kernel's arrays to the one Result builder. Which runs
it applies to is :func:`adaptarm.jit.capability.supports`; the binding machinery is
:mod:`adaptarm.jit.binding`.
"""

from __future__ import annotations

import math
import sys
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..._version import __version__
from ...errors import ScenarioError, SimulationError
from ...jit.binding import bind, compile_shared, compiles_first, first_call, kernel_module
from ...jit.capability import plant_kernel_model, supports
from ...jit.prewarm import start as start_prewarm
from ...models.base import RobotModel
from ...models.kernels import KernelSet, kernels_for, pack_geometry, register_kernels  # noqa: F401  (re-exported)
from ...plants.kernels import no_sensor
from ...trajectories import TRAJ_PYTHON, flat_start, flat_trajectory
from ..result import Result, build_result, frozen_buffer
from ..sampled import sample_plan, sample_times
from ..summary import row_size


# ------------------------------------------------------------------- binding loop to kernels
def loop_module(kernels: KernelSet | str, law=None):
    """The compiled loop (source :mod:`adaptarm.simulation.compiled._loop`) bound to a kernel
    set, with the controller's step bound to the same set
    (:func:`adaptarm.control.compiled.step_module`) in its ``STEP`` import: the source of
    ``_loop`` with those lines pointing at the kernel module and the bound step is written to
    :func:`adaptarm.jit.binding.cache_dir` under a name hashing every source it depends on
    (written only when absent, so Numba's on-disk cache stays valid) and imported. ``law``
    (a controller or Law class): a law of the :class:`adaptarm.control.Law` interface gets a
    loop of its own, bound to its slot; a built-in law: its law set's loop
    (:data:`adaptarm.control.catalogue.BUILTIN_LAW_SETS`); None: the first set's.
    """
    cls = law if law is None or isinstance(law, type) else type(law)
    key = (kernels.module if isinstance(kernels, KernelSet) else kernels, cls)
    got = _LOOPS.get(key)
    if got is None:
        got = _LOOPS[key] = _loop_module(kernels, law)
    return got


#: (kernel module, law class) -> the bound loop module, once per process (as ``bind`` binds)
_LOOPS: dict[tuple[str, Any], Any] = {}


def _loop_module(kernels: KernelSet | str, law):
    from ...control.compiled import law_slot, step_module
    from . import _loop

    step = step_module(kernels, announce=False, law=law)
    tag = law_slot(law)[1]
    what = "the closed loop"
    if tag:
        from ...control.law import Law

        cls = law if isinstance(law, type) else type(law)
        assert issubclass(cls, Law)  # (a tag: a law of the interface)
        if cls.builtin:  # a built-in law set's loop (not the first set's)
            what += " of laws " + ", ".join(dict.fromkeys(str(c.name) for c in cls.law_set()))
        else:
            what += f" of law {cls.__qualname__}"
    loop = bind(_loop, kernels, "loop", extra={"STEP": step.__name__}, tag=tag, announce=what)
    if loop._OWN_STEP:  # the loop's first compile waits for the plant's steps too
        compile_shared(loop, loop.rk4_hold)
    return loop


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
    traj: tuple  # the trajectory for the loop (flat_trajectory; code TRAJ_PYTHON: read ``ref``)
    ref: tuple[np.ndarray, ...]  # (q_d, q_d', q_d''): (n_samples + 1, n) each, or (0, n)
    h: float
    n_samples: int
    every: int
    substeps: int
    plant_bps: np.ndarray
    P: np.ndarray
    geom: Any  # the kernel set's geom (a float array, or a structure of arrays)
    geom_after: Any  # the plant's geom after a payload change (geom itself without one)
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
        return (
            not self.sensor.enabled
            and pa.a_kind == 0
            and pa.d_kind == 0
            and pa.torque_limit.size == 0
            and not pa.friction
            and pa.payload_at == np.inf
        )


def pack_run(
    plant,
    controller,
    trajectory,
    *,
    duration,
    rate_hz,
    output_dt,
    initial_q=None,
    initial_qd=None,
    substeps=4,
    true_model=None,
    ref=None,
    sensor=None,
    checked=False,
) -> RunArrays:
    """Arrays of one run (raises SimulationError where the compiled loop does not apply;
    ``checked``: the caller has had :func:`~adaptarm.jit.capability.supports` find
    nothing against these objects already, so it is not asked again).

    ``ref`` may pass the reference (q_d, q_d', q_d'') at the samples when already computed.
    Otherwise a trajectory that :func:`adaptarm.trajectories.flat_trajectory` knows is
    evaluated inside the loop, sample by sample, and any other is sampled here.
    """
    n = plant.dof
    if controller.dof != n or trajectory.dof != n:
        raise SimulationError(
            f"joint counts differ: plant {n}, controller {controller.dof}, trajectory "
            f"{trajectory.dof}"
        )
    reason = None if checked else supports(plant, controller, sensor)
    if reason:
        raise SimulationError(f"compiled engine: {reason}")
    n_samples, every, h = sample_plan(duration, rate_hz, output_dt)
    pm = plant_kernel_model(plant, controller.model)
    ks = kernels_for(pm)
    assert ks is not None  # the compiled engine runs models with kernels (choose_engine)
    traj = flat_trajectory(trajectory) if ref is None else SAMPLED_TRAJECTORY
    if traj[0] != TRAJ_PYTHON:
        ref = (np.empty((0, n)),) * 3
        if initial_q is None:  # q_d(0), with no compile before the loop's
            initial_q = flat_start(traj)
    elif ref is None:
        ref = trajectory.sample(sample_times(n_samples, h))
    q0 = np.array(ref[0][0], float) if initial_q is None else np.array(initial_q, float)
    qd0 = np.zeros(n) if initial_qd is None else np.array(initial_qd, float)
    model = true_model if true_model is not None else plant.model
    if model.n_parameters != controller.n_parameters:
        raise SimulationError(
            f"compiled engine: the true model has {model.n_parameters} parameters and the "
            f"controller {controller.n_parameters}; pass true_model in the controller's layout"
        )
    pa = plant.arrays(pm)
    P = np.ascontiguousarray(model.parameters, dtype=float)
    payload = getattr(plant, "payload", None)
    geom = pack_geometry(ks.geometry(pm))
    geom_after = geom
    if payload is not None:  # V reads the plant's P and P_after: one layout for both
        from ...models.payload import with_payload

        if not (
            np.array_equal(P, pa.P)
            and np.array_equal(with_payload(model, payload).parameters, pa.P_after)
        ):
            raise SimulationError(
                "compiled engine: with a payload the true model's parameters "
                "must be the plant's kernel parameters"
            )
        # the plant's own geometry with the payload (a URDF robot's kernels read the bodies'
        # inertias from it; the analytic ones read P_after)
        geom_after = pack_geometry(ks.geometry(with_payload(pm, payload)))
    loop = loop_module(ks, controller)
    if compiles_first(loop):  # what the run compiles besides the loop, compiled beside it
        kernels_of = kernels_for(controller.model)
        # the controller step where it is compiled on its own, for the first built-in law
        # set's (the paper's law and its comparisons; a larger set's step, concurrent
        # learning's, would keep the loop waiting longer than it takes to compile it here)
        from ...control.compiled import law_slot

        law = type(controller)
        step = plant_steps = None
        # (a law class the second process imports by its name: a built-in law)
        if (
            loop._OWN_STEP
            and getattr(sys.modules.get(law.__module__), law.__qualname__, None) is law
        ):
            plant_steps = (law, pa)  # the plant's RK4 steps, in this law set's loop
            if not law_slot(law)[1]:
                p = controller.n_parameters
                step = (law, controller.n_states - n - p, controller.arrays())
        start_prewarm(
            "adaptarm.simulation.compiled.engine:warm_first_run",
            kernel_module(ks),
            geom,
            None if kernels_of is None else kernel_module(kernels_of),
            None if kernels_of is None else pack_geometry(kernels_of.geometry(controller.model)),
            n,
            controller.n_parameters,
            getattr(plant, "input_scaling_change", None) is not None,
            step,
            plant_steps,
        )
    return RunArrays(
        loop=loop,
        q0=q0,
        qd0=qd0,
        x0=controller.initial_state(),
        traj=traj,
        ref=tuple(np.ascontiguousarray(a, dtype=float) for a in ref),
        h=h,
        n_samples=n_samples,
        every=every,
        substeps=int(substeps),
        plant_bps=np.array(sorted(float(b) for b in plant.breakpoints), dtype=float),
        P=P,
        geom=geom,
        geom_after=geom_after,
        A=np.ascontiguousarray(plant.input_scaling, dtype=float),
        law=controller.arrays(),
        lyap=lyapunov_arrays(model, controller, plant.input_scaling),
        plant=pa,
        sensor=no_sensor(n) if sensor is None else sensor.arrays(n_samples),
    )


def warm_first_run(
    kernels: str,
    geom,
    own: str | None,
    own_geom,
    n: int,
    p: int,
    changing_A: bool = False,
    step=None,
    plant=None,
) -> None:
    """Compile what a first compiled run compiles besides its loop, with the argument types
    the run gives each (run in a second process while the loop compiles,
    :mod:`adaptarm.jit.prewarm`): first the controller step (``step``: the law's class, the
    number of the controller's states after z and P_hat and its ``L``, for
    :func:`~adaptarm.simulation.compiled._loop.step_types`) and the plant's RK4 steps
    (``plant``: the law's class and the plant's PlantArrays, for
    :func:`~adaptarm.simulation.compiled._loop.plant_types`), the largest, which the loop's
    compile waits for, then in the order the run reaches them the trajectory kernels
    the loop calls, the loop's kernel set's own functions (its ``prewarm(geom)`` hook, where it
    has one), then the controller model's regressor over a series (``own``, ``own_geom``: the
    drift monitor's excitation measure), the metric row of a Result's read-only series and, for
    a plant whose A changes (``changing_A``), the Result's A(t) series."""
    import importlib

    from ...control.compiled import regressor_series
    from ...plants.kernels import A_STEP, input_scaling_grid
    from ...trajectories import compile_kernels
    from ..summary import series_row

    def controller_step():
        if step is not None:
            law, m, L = step
            loop = loop_module(kernels, law)
            loop.controller_step.compile(loop.step_types(n, p, m, geom, L))

    def plant_steps():
        if plant is not None:
            law, PA = plant
            loop = loop_module(kernels, law)
            loop.rk4_hold.compile(loop.plant_types(n, geom, PA))

    def trajectory_kernels():
        compile_kernels(np.empty((3, n)))

    def kernel_set_hook():
        hook = getattr(importlib.import_module(kernels), "prewarm", None)
        if hook is not None:
            hook(geom)

    def own_regressor():
        if own is not None:
            z = np.zeros((1, n))
            for _ in regressor_series(own, own_geom, z, z, z, z, n, p):
                pass

    def metric_row():
        e = np.zeros((1, n))
        e.setflags(write=False)
        V = np.zeros((1, 1))[:, 0]
        V.setflags(write=False)
        series_row(e, e, V)

    def scaling_series():
        if changing_A:  # (the Result's grid: a read-only series; the plant's arrays)
            t = np.zeros(2)
            t.setflags(write=False)
            A = np.ones(n)
            input_scaling_grid(t, A, int(A_STEP), 0.0, A.copy(), 0.0, np.empty((2, n)))

    for work in (
        controller_step,
        plant_steps,
        trajectory_kernels,
        kernel_set_hook,
        own_regressor,
        metric_row,
        scaling_series,
    ):
        try:
            work()
        except Exception:  # noqa: BLE001 - only a cache left colder: the run compiles it
            pass


#: a run of fewer plant RK4 steps (samples x substeps) than this is called directly: it ends
#: within some tens of milliseconds; a longer one runs on a thread of its own, watched
WATCH_STEPS = 200_000
#: seconds between two looks of the watching thread at a running loop
POLL_S = 0.02


def run_arrays(
    ra: RunArrays, x, T, Y, TAU, E, R, V, QM, REF, metrics, store=True, max_wall_s: float = math.inf
):
    """The compiled loop on one run's arrays (``run_one`` of ``ra.loop``), with ``x``
    the controller state, updated in place, and the output arrays it writes (T (N,), Y
    (N, 2n + s), TAU, E, R (N, n), V (N,), QM (N, 2n) or (0, 0) without a sensor, REF
    (3, N, n), metrics (``row_size(n)``); with ``store`` False only x and metrics are
    written). Returns (status, samples completed, plant evaluations).

    A long run (:data:`WATCH_STEPS`) runs watched (:func:`watched`): the wall-time budget
    ``max_wall_s`` (``simulation.max_wall_s``) and Ctrl-C stop it.

    Raises
    ------
    SimulationError
        When the wall-time budget is spent (the message of
        :class:`adaptarm.simulation.continuous.WallClock`, as in the Python loop).
    KeyboardInterrupt
        On Ctrl-C during the run (the loop stopped; its outputs are incomplete).
    """
    lyap = ra.lyap
    run = ra.loop.run_one
    ctl = np.zeros(3)
    args = (
        ra.q0,
        ra.qd0,
        x,
        ra.traj,
        *ra.ref,
        ra.h,
        ra.n_samples,
        ra.every,
        ra.substeps,
        ra.plant_bps,
        ra.geom,
        ra.geom_after,
        ra.plant,
        ra.sensor,
        ra.law,
        lyap["want_V"],
        ra.P,
        lyap["LKi"],
        lyap["ML"],
        lyap["Q_inv"],
        store,
        T,
        Y,
        TAU,
        E,
        R,
        V,
        QM,
        REF,
        metrics,
        ctl,
    )
    with first_call(ra.loop, ra.loop.sample_loop):
        if ra.n_samples * ra.substeps < WATCH_STEPS:
            return run(*args)
        return watched(run, args, ctl, h=ra.h, duration=ra.n_samples * ra.h, max_wall_s=max_wall_s)


def watched(fn, args, ctl, *, h: float, duration: float, max_wall_s: float = math.inf):
    """``fn(*args)``, a compiled loop that releases the GIL and takes the control array
    ``ctl`` (see the loop's ``run_one``), on a thread of its own while this thread watches it.

    From the moment the loop starts (``ctl[2]``: compilation is not counted) the wall time is
    checked by :class:`adaptarm.simulation.continuous.WallClock` at the loop's progress
    ``ctl[1] h``, every :data:`POLL_S`; when it raises, or this thread is interrupted (Ctrl-C
    raises KeyboardInterrupt here, in the main thread), ``ctl[0]`` asks the loop to stop, it is
    waited for and the exception goes on. An exception of ``fn`` is raised here.
    """
    from ..continuous import WallClock

    out: dict[str, Any] = {}

    def target():
        try:
            out["value"] = fn(*args)
        except BaseException as exc:  # raised again in the caller's thread
            out["error"] = exc

    thread = threading.Thread(target=target, name="adaptarm-loop", daemon=True)
    clock = None
    thread.start()
    try:
        while True:
            thread.join(POLL_S)
            if not thread.is_alive():
                break
            if clock is None:
                if ctl[2]:
                    clock = WallClock(max_wall_s, duration)
            else:
                clock.check(int(ctl[1]) * h)
    except BaseException:
        ctl[0] = 1
        thread.join()
        raise
    if "error" in out:
        raise out["error"]
    return out["value"]


STATUS = {
    1: "the closed loop diverged: the state became non-finite",
    2: "the closed loop diverged: the inertia matrix D(q) lost positive definiteness",
    3: "the closed loop was stopped",
}
_STATUS = STATUS


#: the flat trajectory that has the loop read the reference from arrays (a sampled reference,
#: a batch's shared references)
SAMPLED_TRAJECTORY = flat_trajectory(None)


def simulate_compiled(
    plant,
    controller,
    trajectory,
    *,
    duration: float,
    rate_hz: float = 1000.0,
    output_dt: float = 1e-3,
    initial_q=None,
    initial_qd=None,
    substeps: int = 4,
    true_model: RobotModel | None = None,
    scenario: dict | None = None,
    sensor=None,
    checked: bool = False,
    max_wall_s: float = math.inf,
) -> Result:
    """Sampled-data closed loop in compiled code; same semantics and Result as
    :func:`adaptarm.simulation.sampled.simulate_sampled` (``checked``: as for
    :func:`pack_run`; ``max_wall_s``: the budget of wall time, s, ``simulation.max_wall_s``,
    checked as the loop runs, from when it starts: compilation is not counted).

    Raises
    ------
    SimulationError
        If the compiled loop does not apply to these objects (the message names why), the
        state becomes non-finite or the wall-time budget is spent.
    KeyboardInterrupt
        On Ctrl-C: the loop stops within a block of samples, and no Result is made.
    """
    ra = pack_run(
        plant,
        controller,
        trajectory,
        duration=duration,
        rate_hz=rate_hz,
        output_dt=output_dt,
        initial_q=initial_q,
        initial_qd=initial_qd,
        substeps=substeps,
        true_model=true_model,
        sensor=sensor,
        checked=checked,
    )
    n = plant.dof
    N = ra.n_out
    s = controller.n_states
    sensed = sensor is not None
    # every output series in one buffer that the Result keeps without a copy: the kernel
    # writes through writable views, the Result reads through a read-only view of the same
    # memory (frozen: the writable buffer is dropped here)
    widths = (1, 2 * n + s, n, n, n, 1, 2 * n if sensed else 0, n, n, n)
    buf, ro = frozen_buffer(8 * N * sum(widths))
    whole, whole_ro = np.frombuffer(buf, float), np.frombuffer(ro, float)
    views, frozen, o = [], [], 0
    for w in widths:  # (contiguous slices of the buffer: C arrays, the loop's types)
        views.append(whole[o : o + N * w].reshape(N, w))
        frozen.append(whole_ro[o : o + N * w].reshape(N, w))
        o += N * w
    T, Y, TAU, E, R, V, QM = views[:7]
    # the reference on the output grid (written by the loop): q_d, q_d', q_d'' one block
    o = N * sum(widths[:7])
    REF = whole[o : o + 3 * N * n].reshape(3, N, n)
    metrics = np.empty(row_size(n))
    x = ra.x0.copy()
    status, k_done, nfev = run_arrays(
        ra,
        x,
        T[:, 0],
        Y,
        TAU,
        E,
        R,
        V[:, 0],
        QM if sensed else _NO_QM,
        REF,
        metrics,
        max_wall_s=max_wall_s,
    )
    del views, T, Y, TAU, E, R, V, QM, REF, buf, whole
    if status:
        raise SimulationError(f"{STATUS[status]} at t = {k_done * ra.h:g} s")
    T, Y, TAU, E, R, V, QM = frozen[:7]
    solver = {
        "mode": "sampled",
        "engine": "compiled",
        "rate_hz": rate_hz,
        "method": "RK4",
        "substeps": substeps,
        "nfev": int(nfev),
        "success": True,
        "message": "integration successful",
    }
    if sensed:
        solver["sensor"] = sensor.describe()
    return build_result(
        t=T[:, 0],
        q=Y[:, :n],
        qd=Y[:, n : 2 * n],
        X=Y[:, 2 * n :],
        ref=tuple(frozen[7:]),
        e=E,
        r=R,
        tau=TAU,
        V=V[:, 0],
        plant=plant,
        controller=controller,
        true_model=true_model,
        scenario=scenario,
        solver=solver,
        version=__version__,
        extra=None if not sensed else {"q_measured": QM[:, :n], "qd_measured": QM[:, n:]},
    )


_NO_QM = np.empty((0, 0))


#: values of ``simulation.engine`` for sampled runs
ENGINES = ("auto", "compiled", "python")


def choose_engine(scn, objs, fallback, sensor=None):
    """The sampled-mode engine a validated scenario asks for (``simulation.engine``).

    ``"auto"`` picks :func:`simulate_compiled` where
    :func:`adaptarm.jit.capability.supports` finds nothing, otherwise ``fallback``;
    ``"python"`` always ``fallback``; ``"compiled"`` raises a ScenarioError naming the reason
    when the compiled loop does not apply.
    """
    choice = scn["simulation"].get("engine", "auto")
    if choice == "python":
        return fallback
    reason = supports(objs.plant, objs.controller, sensor, mode=scn["simulation"]["mode"])
    if reason is None:
        return simulate_compiled
    if choice == "compiled":
        raise ScenarioError(f"simulation.engine: 'compiled' does not apply here: {reason}")
    return fallback
