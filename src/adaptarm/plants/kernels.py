"""The plant's actuator faults and the sensor as scalar kernels, written once for every engine.

Each function is compiled by Numba (indexing, arithmetic and ``math`` only, outputs written
into preallocated arrays, nothing allocated). The Python classes of :mod:`adaptarm.plants.faults`
call them, and the compiled sampled loop calls (inlines) the very same functions, so the two
paths give identical numbers.

Actuator side (:class:`~adaptarm.plants.faults.FaultyPlant`), Eq. (4) with faults:

    u = A(t) sat(tau) + d(t),    D(q) q'' + C(q, q') q' + G(q) = u,

sat the per-joint clip to the torque limit, A(t) constant, a step or a ramp
(:data:`A_CONSTANT`, :data:`A_STEP`, :data:`A_RAMP`), d(t) none, a sine or a constant
(:data:`D_NONE`, :data:`D_SINE`, :data:`D_CONSTANT`).

Measurement side (:class:`~adaptarm.plants.faults.Sensor`), at sample k:

    q_m[k]  = quant(q(t_{k-d}) + s_q z_q),      quant(x) = delta round(x / delta),
    qd_m[k] = qd(t_{k-d}) + s_qd z_qd           (measured), or
    qd_m[k] = (q_m[k] - q_m[k-1]) / h           (differentiated; 0 at k = 0),

with z standard normals drawn in advance from the scenario's seeded generator
(:func:`draw_noise`) and d samples of delay (a ring buffer; the first measurement is held
until the delay has passed).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np

#: leaf kernels are inlined into the compiled loop (no call overhead there)
_jit = numba.njit(cache=True, inline="always")

#: kinds of A(t) for :func:`input_scaling_at`
A_CONSTANT, A_STEP, A_RAMP = 0, 1, 2
#: kinds of d(t) for :func:`disturbance`
D_NONE, D_SINE, D_CONSTANT = 0, 1, 2

#: A plant as the compiled loop sees it (``plant.arrays(kernel_model)``): the true P of the
#: model whose kernels give D, C, G, the actuators (the arguments of :func:`actuator_torque`)
#: and, where that model is the rigid base of a friction model, the friction model's P and
#: columns for its kernels in :mod:`adaptarm.models.friction` (``friction`` False: none),
#: and a payload change: the true P becomes ``P_after`` from ``payload_at`` on (inf: never).
PlantArrays = namedtuple(
    "PlantArrays",
    (
        "P",
        "A0",
        "torque_limit",
        "a_kind",
        "a_at",
        "a_to",
        "a_duration",
        "d_kind",
        "d_amplitude",
        "d_omega",
        "friction",
        "fric_P",
        "fric_cols",
        "coulomb_smoothing",
        "P_after",
        "payload_at",
    ),
)

#: A sensor as the compiled loop sees it (``sensor.arrays(n_samples)``): the arguments of
#: :func:`sensor_measure`, with the run's noise and fresh state; ``enabled`` False: the
#: controller reads the true state (:func:`no_sensor`).
SensorArrays = namedtuple(
    "SensorArrays",
    (
        "enabled",
        "Zq",
        "Zqd",
        "position_noise",
        "velocity_noise",
        "resolution",
        "differentiated",
        "period",
        "buf",
        "q_prev",
    ),
)


def plant_arrays(
    P,
    A0,
    *,
    torque_limit=None,
    a_kind=A_CONSTANT,
    a_at=0.0,
    a_to=None,
    a_duration=0.0,
    d_kind=D_NONE,
    d_amplitude=None,
    d_omega=0.0,
    fric_P=None,
    fric_cols=None,
    coulomb_smoothing=1.0,
    P_after=None,
    payload_at=math.inf,
) -> PlantArrays:
    """A :data:`PlantArrays` with fixed types (contiguous float arrays, int kinds, float
    times): one compiled signature for every plant (``P_after`` defaults to P: no change)."""

    def vec(v, default):
        return np.array(default if v is None else v, dtype=float).reshape(-1)

    A0 = vec(A0, None)
    n = A0.shape[0]
    friction = fric_P is not None
    return PlantArrays(
        P=vec(P, None),
        A0=A0,
        torque_limit=vec(torque_limit, np.zeros(0)),
        a_kind=int(a_kind),
        a_at=float(a_at),
        a_to=vec(a_to, A0),
        a_duration=float(a_duration),
        d_kind=int(d_kind),
        d_amplitude=vec(d_amplitude, np.zeros(n)),
        d_omega=float(d_omega),
        friction=bool(friction),
        fric_P=vec(fric_P, np.zeros(0)),
        fric_cols=np.array(
            np.zeros((n, 3)) if fric_cols is None else fric_cols, dtype=np.int64
        ).reshape(n, 3),
        coulomb_smoothing=float(coulomb_smoothing),
        P_after=vec(P_after, P),
        payload_at=float(payload_at),
    )


def sensor_arrays(
    n, Zq, Zqd, *, position_noise, velocity_noise, resolution, differentiated, period, delay_samples
) -> SensorArrays:
    """A :data:`SensorArrays` with fixed types and fresh state (ring buffer, previous q_m)."""
    return SensorArrays(
        enabled=True,
        Zq=np.ascontiguousarray(Zq, dtype=float),
        Zqd=np.ascontiguousarray(Zqd, dtype=float),
        position_noise=float(position_noise),
        velocity_noise=float(velocity_noise),
        resolution=float(resolution),
        differentiated=bool(differentiated),
        period=float(period),
        buf=np.zeros((int(delay_samples) + 1, 2, n)),
        q_prev=np.zeros(n),
    )


def no_sensor(n: int) -> SensorArrays:
    """The :data:`SensorArrays` of exact measurement (the controller reads the true state):
    the types of :func:`sensor_arrays`, no noise, ``enabled`` False."""
    none = np.zeros((0, n))
    return SensorArrays(
        False, none, none, 0.0, 0.0, 0.0, False, 1.0, np.zeros((1, 2, n)), np.zeros(n)
    )


@_jit
def input_scaling_at(t, A0, a_kind, a_at, a_to, a_duration, out):
    """True A(t) into ``out`` (n,): A0 before ``a_at``; then ``a_to`` for a step, or the linear
    ramp A0 + s (a_to - A0), s = (t - a_at) / a_duration, up to ``a_at + a_duration``."""
    n = A0.shape[0]
    if a_kind == A_CONSTANT or t < a_at:
        for i in range(n):
            out[i] = A0[i]
    elif a_kind == A_STEP or t >= a_at + a_duration:
        for i in range(n):
            out[i] = a_to[i]
    else:
        s = (t - a_at) / a_duration
        for i in range(n):
            out[i] = A0[i] + s * (a_to[i] - A0[i])


@numba.njit(cache=True)
def input_scaling_grid(t, A0, a_kind, a_at, a_to, a_duration, out):  # pragma: no cover - compiled
    """:func:`input_scaling_at` at every point of the grid ``t`` (N,) into the rows of ``out``
    (N, n): the A(t) series of a Result (cached on disk like every kernel, so a run loads it)."""
    for k in range(t.shape[0]):
        input_scaling_at(t[k], A0, a_kind, a_at, a_to, a_duration, out[k])


@_jit
def disturbance(t, d_kind, d_amplitude, d_omega, out):
    """Disturbance torque d(t) into ``out`` (n,): amplitude sin(omega t), the amplitude, or 0."""
    n = out.shape[0]
    if d_kind == D_SINE:
        s = math.sin(d_omega * t)
        for i in range(n):
            out[i] = d_amplitude[i] * s
    elif d_kind == D_CONSTANT:
        for i in range(n):
            out[i] = d_amplitude[i]
    else:
        for i in range(n):
            out[i] = 0.0


@_jit
def saturate(tau, torque_limit, out):
    """sat(tau) into ``out``: tau_i clipped to [-limit_i, limit_i]; an empty ``torque_limit``
    means no limit."""
    n = tau.shape[0]
    if torque_limit.shape[0] == 0:
        for i in range(n):
            out[i] = tau[i]
    else:
        for i in range(n):
            out[i] = min(max(tau[i], -torque_limit[i]), torque_limit[i])


@_jit
def actuator_torque(
    t,
    t_A,
    tau,
    A0,
    torque_limit,
    a_kind,
    a_at,
    a_to,
    a_duration,
    d_kind,
    d_amplitude,
    d_omega,
    w,
    out,
):
    """The joint torque the actuators produce, u = A(t_A) sat(tau) + d(t), into ``out`` (n,).

    ``t_A`` is the time at which A is read: t itself, except for a step of A, which an
    integration interval [a, b] resolves by its midpoint (see
    :meth:`adaptarm.plants.faults.FaultyPlant.piece`). ``w`` (n,) is workspace.
    """
    n = tau.shape[0]
    input_scaling_at(t_A, A0, a_kind, a_at, a_to, a_duration, w)
    saturate(tau, torque_limit, out)
    for i in range(n):
        out[i] = w[i] * out[i]
    if d_kind != D_NONE:
        disturbance(t, d_kind, d_amplitude, d_omega, w)
        for i in range(n):
            out[i] = out[i] + w[i]


@_jit
def sensor_measure(
    q,
    qd,
    k,
    Zq,
    Zqd,
    j,
    position_noise,
    velocity_noise,
    resolution,
    differentiated,
    period,
    buf,
    q_prev,
    q_m,
    qd_m,
):
    """The measurement (q_m, qd_m) of sample ``k`` (0, 1, ... in time order) into q_m, qd_m.

    Parameters
    ----------
    q, qd : ndarray, shape (n,)
        True state at the sample.
    k : int
        Sample index since the sensor's reset.
    Zq, Zqd : ndarray, shape (rows, n)
        Standard normals (:func:`draw_noise`); row ``j`` serves this sample (read only where
        the matching standard deviation is non-zero and, for Zqd, the velocity is measured).
    position_noise, velocity_noise : float
        Standard deviations s_q, s_qd.
    resolution : float
        Encoder step delta = 2 pi / counts; 0 for no quantisation.
    differentiated : bool
        qd_m is the backward difference of q_m instead of the noisy velocity.
    period : float
        Sample period h.
    buf : ndarray, shape (d + 1, 2, n)
        Ring buffer of the last d + 1 measurements (d = samples of delay), state.
    q_prev : ndarray, shape (n,)
        The previous (undelayed) q_m, state of the differentiated velocity.
    q_m, qd_m : ndarray, shape (n,), outputs
    """
    n = q.shape[0]
    for i in range(n):
        x = q[i]
        if position_noise != 0.0:
            x = x + position_noise * Zq[j, i]
        if resolution > 0.0:
            x = resolution * np.rint(x / resolution)
        q_m[i] = x
    if differentiated:
        for i in range(n):
            qd_m[i] = 0.0 if k == 0 else (q_m[i] - q_prev[i]) / period
            q_prev[i] = q_m[i]
    else:
        for i in range(n):
            v = qd[i]
            if velocity_noise != 0.0:
                v = v + velocity_noise * Zqd[j, i]
            qd_m[i] = v
    d = buf.shape[0] - 1
    if d > 0:
        slot = k % (d + 1)
        for i in range(n):
            buf[slot, 0, i] = q_m[i]
            buf[slot, 1, i] = qd_m[i]
        src = 0 if k < d else (k - d) % (d + 1)
        for i in range(n):
            q_m[i] = buf[src, 0, i]
            qd_m[i] = buf[src, 1, i]


def draw_noise(rng, rows: int, n: int, position: bool, velocity: bool):
    """Standard normals for ``rows`` samples, in the order a sensor uses them: per sample, n
    position values (if ``position``), then n velocity values (if ``velocity``).

    Drawing them in one block gives the same numbers as drawing sample by sample (and as
    ``rng.normal(0, s, n) == s * rng.standard_normal(n)`` bit for bit), so the Python sensor,
    which draws in chunks, and the compiled loop, which draws the whole run up front, see the
    same noise. ``rng`` may be None where nothing is drawn (``rows`` 0). Returns (Zq, Zqd),
    each (rows, n), or (0, n) where unused.
    """
    w = n * (int(position) + int(velocity))
    Z = rng.standard_normal((rows, w)) if w and rows else np.zeros((rows, w))
    empty = np.zeros((0, n))
    Zq = np.ascontiguousarray(Z[:, :n]) if position else empty
    Zqd = np.ascontiguousarray(Z[:, n * int(position) :]) if velocity else empty
    return Zq, Zqd


__all__ = [
    "PlantArrays",
    "SensorArrays",
    "plant_arrays",
    "sensor_arrays",
    "no_sensor",
    "A_CONSTANT",
    "A_STEP",
    "A_RAMP",
    "D_NONE",
    "D_SINE",
    "D_CONSTANT",
    "input_scaling_at",
    "input_scaling_grid",
    "disturbance",
    "saturate",
    "actuator_torque",
    "sensor_measure",
    "draw_noise",
]
