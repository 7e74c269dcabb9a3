"""The compiled sampled-data closed loop, generic over one model's kernel set.

This module is written once, as a template bound to the two-link kernels (the import marked
``KERNELS`` below). :func:`adaptarm.simulation.compiled.engine.loop_module` binds it to a model's kernels
(:func:`adaptarm.jit.binding.bind`) by writing a copy of this source, with that line changed and
the line marked ``STEP`` importing the controller's step bound to the same kernels
(:mod:`adaptarm.control._step`), into the cache folder under a name that hashes every source
file the loop depends on, and importing it: each kernel set and
each version of the equations gets its own on-disk Numba cache (a second process pays no
compilation, and an edited kernel is never served from a stale cache). Only absolute imports
may appear here.

Semantics are those of :func:`adaptarm.simulation.sampled.simulate_sampled`: at each sample
t_k = k h the controller evaluates tau_k and its state derivative f, updates its state by
x_{k+1} = x_k + h f (forward Euler) and applies its post-update (projection clip), and the
plant of Eq. (4) is integrated over [t_k, t_{k+1}] by ``substeps`` classical RK4 steps with
tau_k held (split at plant breakpoints).

Kernel interface
----------------
Every equation is a kernel owned by its concept's module; this template only composes them:

- model kernels (the ``KERNELS`` import; one module per model type, registered with
  :func:`adaptarm.simulation.compiled.engine.register_kernels`): ``mass_matrix(q, P, geom, out)``,
  ``coriolis_matrix(q, qd, P, geom, out)``, ``gravity(q, P, geom, out)``,
  ``friction(qd, P, geom, out)`` (joint friction torques, zero for rigid models),
  ``regressor(q, qd, qr_d, qr_dd, geom, out)``; ``geom`` is the model's structural constants
  (a float array, or a structure such as a URDF robot's arrays). Optional hooks, used where
  the set has them: ``mass_bias(q, qd, P, geom, D, h)`` (D and C q' + G in one pass, so
  :func:`plant_derivative` never forms C), ``dynamics(q, qd, P, geom, D, Cm, G)`` (D, C, G in
  one pass, sharing their sines and cosines), ``FRICTION = False`` (a rigid model: its zero
  ``friction`` is skipped), ``workspace(geom)`` (the run's own work arrays,
  taken once in :func:`run_one`) and ``SHAPE = (n, p)`` (a model of one size: the
  sample loop's work arrays live in its stack frame in that shape, which lets the compiler
  keep small vectors in registers; the paper's arm runs 18-36 % faster so).
  A model with friction columns gets its set from :mod:`adaptarm.models.kernels_friction`
  over its base model's set.
- the controller (the ``STEP`` import, :mod:`adaptarm.control._step` bound to the same kernel
  set): :func:`controller_step` (Eqs. 1-3, the regressor, the law) at each sample, and
  :func:`adaptarm.control.kernels.discrete_update` (forward Euler and the projection clip),
  the update the real-time step makes too; the loop also takes the kernel set's fixed shape
  (``SHAPE``) and the work arrays in its frame from there. A law packs all its numbers as one
  ``LawArrays`` namedtuple ``L`` (``law.arrays()``); a batch passes the laws stacked and takes
  run r with ``law_at(S, r)``. Further law kernels read here: ``filter_signals`` (the true
  state's signals with a sensor), ``all_finite``, ``lyapunov_value`` (A1).
- metrics (:mod:`adaptarm.simulation.summary`): ``metrics_add`` per output point,
  ``metrics_finish`` at the end, the row layout of ``row_size(n)``.
- plant kernels (:mod:`adaptarm.plants.kernels`, :mod:`adaptarm.plants.dynamics`):
  ``actuator_torque`` (u = A(t) sat(tau) + d(t)), ``saturate``, ``joint_acceleration``
  (Eq. 4 with the plant's friction and armature, one SPD solve) and ``zoh_rk4`` (the RK4
  steps with tau held, the source the Python sampled loop runs too); a plant passes its
  numbers as one ``PlantArrays`` namedtuple ``PA`` (``plant.arrays()``), composed here with
  the model kernels into :func:`plant_derivative` (D and C q' + G of the model, then
  ``joint_acceleration``) and :func:`rk4_hold` (u of the actuators at each stage time).
- sensor kernel: ``sensor_measure`` with the sensor's ``SensorArrays`` ``SA``
  (``sensor.arrays(n_samples)``: the run's noise drawn up front from the seeded generator, so
  the measurements equal the Python loop's bit for bit), called before
  :func:`controller_step`: the controller sees the measurement; the Result's e, r, V and the
  metrics are those of the TRUE state, as in the Python loop, and its tau is sat(tau), the
  torque the actuators apply.
"""

import sys

import numpy as np
from numba import njit

from adaptarm.control.kernels import all_finite_jit as all_finite
from adaptarm.control.kernels import discrete_update_jit as discrete_update
from adaptarm.control.kernels import filter_signals_jit as filter_signals
from adaptarm.control.kernels import is_diagonal_jit as is_diagonal
from adaptarm.control.kernels import lyapunov_value_jit as lyapunov_kernel
from adaptarm.jit import llvm_inline
from adaptarm.plants.kernels import A_CONSTANT, A_STEP, D_NONE, PlantArrays, SensorArrays
from adaptarm.plants.kernels import actuator_torque, saturate, sensor_measure
from adaptarm.plants.dynamics import joint_acceleration_jit as joint_acceleration
from adaptarm.plants.dynamics import zoh_rk4
from adaptarm.simulation.summary import metrics_add_jit as metrics_add
from adaptarm.simulation.summary import metrics_finish_jit as metrics_finish
from adaptarm.trajectories import TRAJ_PYTHON, reference_flat
from adaptarm.control._step import controller_step, law_at, _FIXED, _N, _P, _KERNELS_ALLOCATE, _OWN_STEP, _stack_Wn, _stack_Wp, _stack_Wnn, _stack_Psi  # STEP
from adaptarm.models.kernels_two_link import coriolis_matrix, friction, gravity, mass_matrix, regressor  # KERNELS

#: Numba's disk cache keys a function on its own file only, not on the files of the kernels it
#: inlines, so only the generated copies (whose file names hash every source they depend on,
#: see adaptarm.simulation.compiled.engine.loop_module) are cached; this template itself never is.
_CACHE = __name__ != "adaptarm.simulation.compiled._loop"

#: status codes of :func:`run_one` (STOPPED: the caller asked the loop to stop)
OK, NONFINITE, NOT_DEFINITE, STOPPED = 0, 1, 2, 3
#: plant RK4 steps between two looks of the sample loop at its control array ``ctl``: every
#: 1000 samples with one substep, every sample with 1000
CHECK_STEPS = 1000


#: the kernel set's module, and its optional hooks (models/kernels.py): ``mass_bias`` (D and
#: C q' + G in one pass of its recursions) and ``workspace`` (geom with private work arrays)
_KSET = sys.modules.get(mass_matrix.py_func.__module__)
_OWN_MASS_BIAS = hasattr(_KSET, "mass_bias")


@njit(cache=_CACHE, inline="always")
def _no_mass_bias(q, qd, P, geom, D, h):  # pragma: no cover - never called
    pass


@njit(cache=_CACHE, inline="always")
def _same_workspace(geom):
    return geom


@njit(cache=_CACHE, inline="always")
def _no_dynamics(q, qd, P, geom, D, Cm, G):  # pragma: no cover - never called
    pass


own_mass_bias = getattr(_KSET, "mass_bias", _no_mass_bias)
_OWN_DYNAMICS = hasattr(_KSET, "dynamics")
own_dynamics = getattr(_KSET, "dynamics", _no_dynamics)
#: whether the model's ``friction`` kernel can give anything but zeros (a rigid set says
#: ``FRICTION = False``: the plant then skips it)
_MODEL_FRICTION = getattr(_KSET, "FRICTION", True)
workspace = getattr(_KSET, "workspace", _same_workspace)
_workspace_py = getattr(workspace, "py_func", workspace)
@njit(cache=_CACHE, inline="always")
def mass_and_bias(q, qd, P, geom, D, Cm, h):
    """D(q) into ``D`` and C(q, q') q' + G(q) into ``h``: the kernel set's own ``mass_bias``
    where it has one, otherwise C (into ``Cm``) and G from its ``dynamics`` hook or its three
    kernels."""
    if _OWN_MASS_BIAS:
        own_mass_bias(q, qd, P, geom, D, h)
    else:
        if _OWN_DYNAMICS:  # D, C, G in one pass (shared sines and cosines)
            own_dynamics(q, qd, P, geom, D, Cm, h)
        else:
            mass_matrix(q, P, geom, D)
            coriolis_matrix(q, qd, P, geom, Cm)
            gravity(q, P, geom, h)
        for i in range(q.shape[0]):
            acc = 0.0
            for j in range(q.shape[0]):
                acc += Cm[i, j] * qd[j]
            h[i] = acc + h[i]


@njit(cache=_CACHE, inline="always")
def plant_derivative(q, qd, u, geom, P, friction_on, fric_P, fric_cols, coulomb_smoothing, D,
                     Cm, G, Lw, f, rhs, qdd):
    """q'' of Eq. (4) with the plant's friction and armature, into ``qdd``:

    (D(q) + diag I_a) q'' = u - C(q, q') q' - G(q) - (F_v q' + F_c sigma(q')),

    for the joint torque u = A(t_A) sat(tau) + d(t) that the actuators produce
    (``actuator_torque``, which :func:`rk4_hold` evaluates at each stage time).

    D, C, G and the model's own friction come from the loop's kernel set with P; a plant whose
    friction model is not the loop's (a rigid controller on a plant with friction) brings it
    as ``friction_on`` with ``fric_P``, ``fric_cols`` (the friction model's kernels). The
    plant's numbers are the fields of its PlantArrays, passed one by one (taking arrays out of
    a tuple inside the hot loop costs reference counts); D, Cm, G, Lw, f, rhs are workspace.
    The right-hand side and the solve are :func:`adaptarm.plants.dynamics.joint_acceleration`.
    Returns False if D is not positive definite.
    """
    n = q.shape[0]
    mass_and_bias(q, qd, P, geom, D, Cm, G)  # G holds C q' + G (+ the model's friction)
    if _MODEL_FRICTION:
        friction(qd, P, geom, qdd)  # qdd is scratch until the solve
        for i in range(n):
            G[i] = G[i] + qdd[i]
    return joint_acceleration(qd, u, D, G, friction_on, fric_P, fric_cols, coulomb_smoothing,
                              Lw, f, rhs, qdd)


@njit(cache=_CACHE, inline="always")
def plant_stage(t, stage, q, qd, tau, S, out):
    """q'' of one RK4 stage at time t into ``out`` (the stage acceleration of
    :func:`adaptarm.plants.dynamics.zoh_rk4`): u = A(t_A) sat(tau) + d(t) of the actuators
    (``actuator_torque``; stage 2 is at stage 1's time, whose u it reuses), then
    :func:`plant_derivative`. ``S`` is (geom, PA, P, mid, D, Cm, G, Lw, u, w, f, rhs) of
    :func:`rk4_hold`; a step of A is read at ``mid``, the interval's midpoint."""
    geom, PA, P, mid, D, Cm, G, Lw, u, w, f, rhs = S
    if stage != 2:
        actuator_torque(t, mid if PA.a_kind == A_STEP else t, tau, PA.A0, PA.torque_limit,
                        PA.a_kind, PA.a_at, PA.a_to, PA.a_duration, PA.d_kind, PA.d_amplitude,
                        PA.d_omega, w, u)
    return plant_derivative(q, qd, u, geom, P, PA.friction, PA.fric_P, PA.fric_cols,
                            PA.coulomb_smoothing, D, Cm, G, Lw, f, rhs, out)


#: the RK4 steps with tau held (:func:`adaptarm.plants.dynamics.zoh_rk4`, the source the
#: Python sampled loop runs) over :func:`plant_stage`, inlined into :func:`rk4_hold`
_rk4_steps = njit(_nrt=_KERNELS_ALLOCATE, inline="always")(zoh_rk4(plant_stage))


@njit(cache=_CACHE, _nrt=_KERNELS_ALLOCATE, error_model="numpy", **llvm_inline.options(_OWN_STEP))
def rk4_hold(q, qd, tau, a, b, substeps, geom, PA, P, a1, a2, a3, a4, qs, vs, D, Cm, G, Lw, u,
             w, f, rhs):
    """``substeps`` classical RK4 steps of the plant from a to b with tau held, in place on
    (q, qd); a1..a4 (n) receive the stage accelerations, qs, vs the stage states. ``PA`` is
    the plant's PlantArrays (its actuators for ``actuator_torque`` at each stage time, its
    friction for :func:`plant_derivative`) and ``P`` its true parameters over
    [a, b] (``PA.P``, or ``PA.P_after`` after a payload change). The steps are
    :func:`adaptarm.plants.dynamics.zoh_rk4` over :func:`plant_stage`.

    On an analytic robot compiled as a function of its own that LLVM inlines into the sample
    loop and the batch, as the controller step
    (:func:`adaptarm.jit.llvm_inline.inline_into_callers`: compiled once, by a first run's
    second process while the loop compiles, the loop's machine code that of the function
    inlined); on a URDF robot inlined into their Numba IR (at most 30 arguments, so that
    Numba can inline the call).

    [a, b] holds no plant breakpoint inside; a step of A is read at its midpoint, as
    :meth:`adaptarm.plants.faults.FaultyPlant.piece` does.
    """
    S = (geom, PA, P, 0.5 * (a + b), D, Cm, G, Lw, u, w, f, rhs)
    return _rk4_steps(q, qd, tau, a, b, substeps, S, a1, a2, a3, a4, qs, vs)


if _OWN_STEP:
    llvm_inline.inline_into_callers(rk4_hold)


@njit(cache=_CACHE, inline="always")
def lyapunov_value(q, r, z, P_hat, P, geom, LKi, ML, Q_inv, q_diagonal, D, eta):
    """V of Eq. (A1) at one instant: D(q) from the model's kernel, then the law's kernel."""
    mass_matrix(q, P, geom, D)
    return lyapunov_kernel(D, r, z, P_hat, P, LKi, ML, Q_inv, q_diagonal, eta)


@njit(cache=_CACHE, inline="always")
def run_workspace(q0, x, P):
    """The workspace :func:`run_one` gives :func:`sample_loop`: 33 vectors of n, 3 of p, 3 of
    m, 3 (n, n) matrices and Psi (n, p) (empty where the loop keeps all but the m-vectors in
    its own frame: a fixed-size kernel set). Plain NumPy: :func:`run_one` runs it as Python,
    :func:`simulate_batch` compiled."""
    n = q0.shape[0]
    p = P.shape[0]
    m = x.shape[0] - n - p
    if _FIXED and (n != _N or p != _P):
        raise ValueError("the kernel set's SHAPE differs from the run's joints and parameters")
    e = 0 if _FIXED else 1
    return (np.empty((33 * e, n)), np.empty((3 * e, p)), np.empty((3, m)),
            np.empty((3 * e, n, n)), np.empty((n * e, p)))


def run_one(q0, qd0, x, TR, Qd, QDd, QDDd, h, n_samples, every, substeps, plant_bps, geom,
            geom_after, PA, SA, L, want_V, P, LKi, ML, Q_inv, store, T, Y, TAU, E, R, V, QM, REF,
            metrics, ctl):
    """One sampled-data run. ``x`` (controller state [z, P_hat, x_f]) is updated in place to
    its value at the end.

    ``TR`` the trajectory as :func:`adaptarm.trajectories.flat_trajectory` gives it: the loop
    evaluates the reference at each sample by its class's kernel; with code ``TRAJ_PYTHON``
    (a trajectory without a kernel, or a batch's shared references) it reads Qd, QDd, QDDd
    (n_samples + 1, n), the reference at the samples, instead. ``PA`` the plant's PlantArrays,
    ``SA`` the sensor's SensorArrays (its ring buffer is state: pass fresh ones), ``L`` the
    law's LawArrays; ``P`` the true parameters in the controller's layout, for V. With
    ``store`` the output grid (every ``every``-th sample) is written to T, Y = [q, q', x], TAU
    (sat(tau)), E, R, V (of the true state), REF (3, ., n: q_d, q_d', q_d'') and, with a
    sensor, QM = [q_m, qd_m] (the measurement the controller saw); ``metrics``
    (``row_size(n)``) always receives the run's metric row (:mod:`adaptarm.simulation.summary`).

    ``ctl`` (3,) float64 is how the caller watches and stops the run while it holds no GIL
    (floats, as every other array the loop writes: a store of an integer there would have the
    compiler reload the loop's integer arrays after it, some 5 % of the paper's loop): the
    loop sets ``ctl[2] = 1`` when it starts, and every ``max(1, CHECK_STEPS // substeps)``
    samples writes the samples completed to ``ctl[1]`` and, if ``ctl[0]`` is nonzero (set by
    another thread: a wall-time budget spent, Ctrl-C), returns STOPPED.

    The workspace is made here, once (:func:`run_workspace`, run as Python), then the sample
    loop (:func:`sample_loop`, compiled; it runs without reference counting where the model's
    kernels allocate nothing). A single run so compiles the sample loop alone, and the batch
    (:func:`simulate_batch`) calls it the same way: a compiled wrapper holding the loop would
    compile and optimise the loop's code once more (some 10 % of a cold compile).

    Returns
    -------
    status : int
        OK, NONFINITE, NOT_DEFINITE or STOPPED.
    k : int
        Number of samples completed.
    nfev : int
        Plant right-hand-side evaluations.
    """
    if workspace is not _same_workspace:  # the run's own work arrays
        # (run as Python, NumPy's allocations: compiled, the hook would compile for this call
        # alone, 1.6 s of a URDF robot's first run; the batch compiles it with the loop)
        geom = _workspace_py(geom)
        geom_after = _workspace_py(geom_after)
    Wn, Wp, Wm, Wnn, Psi = run_workspace.py_func(q0, x, P)
    return sample_loop(q0, qd0, x, TR, Qd, QDd, QDDd, h, n_samples, every, substeps, plant_bps,
                       geom, geom_after, PA, SA, L, want_V, P, LKi, ML, Q_inv, store, T, Y, TAU, E, R, V,
                       QM, REF, metrics, ctl, Wn, Wp, Wm, Wnn, Psi)


def _as_run_one_gives(geom):
    """``geom`` as :func:`run_one` gives it to the loop (with the kernel set's private work
    arrays, where it has a ``workspace`` hook)."""
    return geom if workspace is _same_workspace else _workspace_py(geom)


def step_types(n, p, m, geom, L):
    """The Numba types :func:`sample_loop` calls :func:`controller_step` with, for a run of
    ``n`` joints, ``p`` parameters and ``m`` further controller states (the controller state
    [z, P_hat, x_f] of n + p + m), ``geom`` and ``L`` as :func:`run_one` takes them: what a
    second process compiles the step for while the loop compiles
    (:func:`adaptarm.simulation.compiled.engine.warm_first_run`; the loop then loads it from
    Numba's disk cache). Plain Python."""
    from numba import typeof

    geom = _as_run_one_gives(geom)
    vn, vp, vm = typeof(np.empty(n)), typeof(np.empty(p)), typeof(np.empty(m))
    # (q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, L, e, ed, r, qr_d, qr_dd, a, Psi, tau,
    # dz, dP_hat, dx_f): rows of the loop's work arrays, each a C vector, and Psi (n, p)
    return ((vn,) * 6 + (vp, vm, typeof(geom), typeof(L)) + (vn,) * 6
            + (typeof(np.empty((n, p))), vn, vn, vp, vm))


def plant_types(n, geom, PA):
    """The Numba types :func:`sample_loop` calls :func:`rk4_hold` with, for a run of ``n``
    joints on a plant of PlantArrays ``PA``, ``geom`` as :func:`run_one` takes it: what a
    second process compiles the plant's steps for while the loop compiles (as
    :func:`step_types` for the controller step). Plain Python."""
    from numba import typeof

    geom = _as_run_one_gives(geom)
    vn, mn, f8 = typeof(np.empty(n)), typeof(np.empty((n, n))), typeof(0.0)
    # (q, qd, tau, a, b, substeps, geom, PA, P, a1, a2, a3, a4, qs, vs, D, Cm, G, Lw, u, w, f,
    # rhs): rows of the loop's work arrays (C vectors and (n, n) matrices)
    return ((vn,) * 3 + (f8, f8, typeof(1), typeof(geom), typeof(PA), typeof(PA.P)) + (vn,) * 6
            + (mn, mn, vn, mn) + (vn,) * 4)


@njit(cache=_CACHE, _nrt=_KERNELS_ALLOCATE, error_model="numpy", nogil=True)
def sample_loop(q0, qd0, x, TR, Qd, QDd, QDDd, h, n_samples, every, substeps, plant_bps, geom,
                geom_after, PA, SA, L, want_V, P, LKi, ML, Q_inv, store, T, Y, TAU, E, R, V, QM, REF, metrics,
                ctl, Wn, Wp, Wm, Wnn, Psi):
    """The sample loop of :func:`run_one` on preallocated workspace (Wn (33, n), Wp
    (3, p), Wm (3, m), Wnn (3, n, n), Psi (n, p); with a fixed-size kernel set, all but Wm are
    taken from this function's stack frame instead); allocates nothing."""
    if _FIXED:  # the same work in this function's frame (the model's size, fixed)
        Wn = _stack_Wn()
        Wp = _stack_Wp()
        Wnn = _stack_Wnn()
        Psi = _stack_Psi()
    n = q0.shape[0]
    p = P.shape[0]
    m = x.shape[0] - n - p
    robust, lower, upper = L.robust, L.lower, L.upper
    q_diag = is_diagonal(Q_inv)  # V reads only Q_inv's diagonal then (the paper's gains)
    q, qd, z = Wn[0], Wn[1], Wn[2]
    dz, e, ed, r, qr_d, qr_dd = Wn[3], Wn[4], Wn[5], Wn[6], Wn[7], Wn[8]
    acc, q_d, qd_d, qdd_d, tau = Wn[9], Wn[10], Wn[11], Wn[12], Wn[13]
    ref_k = Wn[10:13]  # (q_d, qd_d, qdd_d) as the (3, n) of reference_flat
    tcode, ts, tv0, tv1, tv2, tA, tW = TR
    own_ref = tcode != TRAJ_PYTHON
    a1, a2, a3, a4, qs, vs = Wn[14], Wn[15], Wn[16], Wn[17], Wn[18], Wn[19]
    G, u, w, f, rhs, tau_s = Wn[20], Wn[21], Wn[22], Wn[23], Wn[24], Wn[25]
    q_m, qd_m = Wn[26], Wn[27]
    P_hat, dP_hat, eta = Wp[0], Wp[1], Wp[2]
    x_f, dx_f, dx_f_t = Wm[0], Wm[1], Wm[2]
    D, Cm, Lw = Wnn[0], Wnn[1], Wnn[2]
    # the true state's signals at output points (with a sensor)
    e_t, ed_t, r_t, qr_d_t, qr_dd_t = Wn[28], Wn[29], Wn[30], Wn[31], Wn[32]
    for i in range(n):
        q[i] = q0[i]
        qd[i] = qd0[i]
        z[i] = x[i]
    for j in range(p):
        P_hat[j] = x[n + j]
    for j in range(m):
        x_f[j] = x[n + p + j]
    sensed = SA.enabled
    plim = PA.torque_limit
    # a payload change: the true P (plant and V) is PA.P_after from PA.payload_at on, and the
    # plant's geometry geom_after (a kernel set that reads the inertias from geom: a URDF
    # robot's; geom itself where the geometry does not change)
    pPa, ppat = PA.P_after, PA.payload_at
    n_out = 0
    to_out = 1  # samples until the next output point
    nfev = 0
    status = OK
    k_done = 0
    # samples until the next look at ctl (a countdown: one compare per sample)
    check_every = max(1, CHECK_STEPS // max(1, substeps))
    to_check = check_every
    ctl[2] = 1
    for k in range(n_samples + 1):
        t_k = k * h
        if own_ref:  # the trajectory's kernel at t_k (what trajectory(t_k) gives)
            reference_flat(tcode, ts, tv0, tv1, tv2, tA, tW, t_k, ref_k)
        else:
            for i in range(n):
                q_d[i] = Qd[k, i]
                qd_d[i] = QDd[k, i]
                qdd_d[i] = QDDd[k, i]
        if sensed:
            sensor_measure(q, qd, k, SA.Zq, SA.Zqd, k, SA.position_noise, SA.velocity_noise,
                           SA.resolution, SA.differentiated, SA.period, SA.buf, SA.q_prev,
                           q_m, qd_m)
        else:
            for i in range(n):
                q_m[i] = q[i]
                qd_m[i] = qd[i]
        controller_step(q_m, qd_m, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, L, e, ed, r, qr_d,
                        qr_dd, acc, Psi, tau, dz, dP_hat, dx_f)
        to_out -= 1
        if to_out == 0:  # an output point (every ``every``-th sample, from k = 0)
            to_out = every
            if sensed:  # e, r of the true state (Eqs. 1-2), as the Python loop reports them
                filter_signals(q, qd, q_d, qd_d, qdd_d, x_f, L.c, L.A_f, L.B_f, L.C_f, e_t,
                               ed_t, r_t, qr_d_t, qr_dd_t, dx_f_t)
            else:
                for i in range(n):
                    e_t[i] = e[i]
                    r_t[i] = r[i]
            if want_V:
                before = t_k < ppat
                Pv = P if before else pPa
                gv = geom if before else geom_after
                v = lyapunov_value(q, r_t, z, P_hat, Pv, gv, LKi, ML, Q_inv, q_diag, D, eta)
            else:
                v = np.nan
            saturate(tau, plim, tau_s)
            metrics_add(metrics, n_out, e_t, tau_s, v)
            if store:
                T[n_out] = t_k
                for i in range(n):
                    Y[n_out, i] = q[i]
                    Y[n_out, n + i] = qd[i]
                    Y[n_out, 2 * n + i] = z[i]
                    TAU[n_out, i] = tau_s[i]
                    E[n_out, i] = e_t[i]
                    R[n_out, i] = r_t[i]
                    REF[0, n_out, i] = q_d[i]
                    REF[1, n_out, i] = qd_d[i]
                    REF[2, n_out, i] = qdd_d[i]
                for j in range(p):
                    Y[n_out, 3 * n + j] = P_hat[j]
                for j in range(m):
                    Y[n_out, 3 * n + p + j] = x_f[j]
                V[n_out] = v
                if sensed:
                    for i in range(n):
                        QM[n_out, i] = q_m[i]
                        QM[n_out, n + i] = qd_m[i]
            n_out += 1
        if k == n_samples:
            k_done = k
            break
        to_check -= 1
        if to_check == 0:
            to_check = check_every
            ctl[1] = k
            if ctl[0] != 0:
                status = STOPPED
                k_done = k
                break
        discrete_update(z, P_hat, x_f, dz, dP_hat, dx_f, h, robust, lower, upper, z, P_hat, x_f)
        # [t_k, t_k + h], split at the plant's breakpoints inside it (plant_bps is sorted)
        a = t_k
        t_next = t_k + h
        ok = True
        while True:
            b = t_next
            for bp in plant_bps:
                if a < bp < t_next:
                    b = bp
                    break
            before = 0.5 * (a + b) < ppat
            Pk = PA.P if before else pPa
            gk = geom if before else geom_after
            ok &= rk4_hold(q, qd, tau, a, b, substeps, gk, PA, Pk, a1, a2, a3, a4, qs, vs, D,
                           Cm, G, Lw, u, w, f, rhs)
            nfev += 4 * substeps
            if b == t_next:
                break
            a = b
        finite = (all_finite(q) and all_finite(qd) and all_finite(z) and all_finite(P_hat)
                  and all_finite(x_f))
        if not finite:
            status = NONFINITE
        elif not ok:
            status = NOT_DEFINITE
        if status != OK:
            k_done = k + 1
            break
    metrics_finish(metrics, n, n_out)
    for i in range(n):
        x[i] = z[i]
    for j in range(p):
        x[n + j] = P_hat[j]
    for j in range(m):
        x[n + p + j] = x_f[j]
    return status, k_done, nfev


@njit(cache=_CACHE, inline="always")
def _plain_plant(P, A):
    """The PlantArrays of the analytic plant of Eq. (4): true P, constant A, no fault or
    friction (a batch runs only these)."""
    n = A.shape[0]
    return PlantArrays(P, A, np.empty(0), A_CONSTANT, 0.0, A, 0.0, D_NONE, np.zeros(n), 0.0,
                       False, np.zeros(0), np.zeros((n, 3), dtype=np.int64), 1.0, P, np.inf)


@njit(cache=_CACHE, inline="always")
def _no_sensor(n):
    """The SensorArrays of exact measurement."""
    return SensorArrays(False, np.empty((0, n)), np.empty((0, n)), 0.0, 0.0, 0.0, False, 1.0,
                        np.zeros((1, 2, n)), np.zeros(n))


@njit(cache=_CACHE, inline="always")
def _batch_member(r, e0, e2, e3, TR, q0, qd0, X0, ref_id, Qd, QDd, QDDd, h, n_samples, every,
                  substeps, plant_bps, P, geom, A, S, want_V, LKi, ML, Q_inv, metrics, X_final,
                  status, k_done, ctl):
    """Run ``r`` of a batch, exactly as alone (the body of :func:`simulate_batch`)."""
    X_final[r] = X0[r]
    u = ref_id[r]
    n = q0.shape[1]
    store = r < 0  # False, as a value: a literal False would type (and compile) a second loop
    P_r = P[r]
    x = X_final[r]
    # as run_one: the run's own work arrays (two, as a run with a payload has), its workspace
    g, g_after = workspace(geom), workspace(geom)
    Wn, Wp, Wm, Wnn, Psi = run_workspace(q0[r], x, P_r)
    st, kd, nf = sample_loop(
        q0[r], qd0[r], x, TR, Qd[u], QDd[u], QDDd[u], h, n_samples, every, substeps,
        plant_bps, g, g_after, _plain_plant(P_r.copy(), A[r]), _no_sensor(n), law_at(S, r),
        want_V[r], P_r, LKi[r], ML[r], Q_inv[r], store, e0, e2, e2, e2, e2, e0, e2, e3,
        metrics[r], ctl, Wn, Wp, Wm, Wnn, Psi)
    status[r] = st
    k_done[r] = kd


@njit(cache=_CACHE, nogil=True)
def simulate_batch(lo, hi, TR, q0, qd0, X0, ref_id, Qd, QDd, QDDd, h, n_samples, every, substeps,
                   plant_bps, P, geom, A, S, want_V, LKi, ML, Q_inv, metrics, X_final, status,
                   k_done, ctl):
    """Runs r = lo..hi-1 of :func:`run_one`, metrics only, without holding the GIL (the
    batch runner spreads a batch over threads by calling this on parts of it).

    Per-run arrays carry a leading run axis (``S``: the stacked LawArrays); ``ref_id[r]``
    selects the run's reference from Qd, QDd, QDDd (U, n_samples + 1, n) (``TR`` the
    ``TRAJ_PYTHON`` flat trajectory: the runs read these arrays). Writes metric rows
    (R, row_size(n)), the final controller state X_final (R, n_states), status (R,) and the
    samples completed (R,); ``ctl`` is shared by the runs (:func:`run_one`: a nonzero
    ``ctl[0]`` stops the run in progress, and each later one at its first look). Each run is computed exactly as alone, so results do not depend on
    how runs are grouped or threaded.
    """
    e0 = np.empty(0)
    e2 = np.empty((0, 0))
    e3 = np.empty((0, 0, 0))
    for r in range(lo, hi):
        _batch_member(r, e0, e2, e3, TR, q0, qd0, X0, ref_id, Qd, QDd, QDDd, h, n_samples,
                      every, substeps, plant_bps, P, geom, A, S, want_V, LKi, ML, Q_inv, metrics,
                      X_final, status, k_done, ctl)
