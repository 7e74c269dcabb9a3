"""Faults of a real robot: drifting actuators, disturbances, torque limits (a plant wrapper) and
an imperfect sensor (noise, encoder quantisation, differentiated velocity, delay) for the
sampled-data loop.

Actuation side, :class:`FaultyPlant` (valid in continuous and sampled runs):

    D(q) q'' + C(q, q') q' + G(q) = A(t) sat(tau) + d(t)                    (Eq. 4 with faults)

with sat the per-joint clip to ``torque_limit``, A(t) an :class:`InputScalingChange` (a step or
a ramp of the actuator gains: ageing, a failing amplifier) and d(t) a :class:`Disturbance`.

Measurement side, :class:`Sensor` (sampled runs only: it acts once per sample):

    q_m[k]  = quant(q(t_{k-d}) + n_q),          quant(x) = delta round(x / delta),
    qd_m[k] = qd(t_{k-d}) + n_qd                (velocity = "measured"), or
    qd_m[k] = (q_m[k] - q_m[k-1]) / h           (velocity = "differentiated"),

with delta = 2 pi / encoder_counts, d = ``delay_samples``, and Gaussian noise n drawn from a
:class:`numpy.random.Generator` seeded from the scenario, so every run is repeatable.

The equations are the kernels of :mod:`adaptarm.plants.kernels`; these classes validate their
settings, pack them as arrays (``arrays()``) and call the kernels, exactly as the compiled loop
does.
"""

from __future__ import annotations

import math

import numpy as np

from .._checks import limit_vector
from .._recent import Recent
from ..errors import ModelError
from . import kernels as K
from .base import Plant


class InputScalingChange:
    """A change of the true input scaling A during a run.

    ``"step"``: A(t) = A0 for t < at, ``to`` afterwards. ``"ramp"``: A moves linearly from A0 at
    ``at`` to ``to`` at ``at + duration`` and stays there.

    Parameters
    ----------
    kind : {"step", "ramp"}
    at : float
        Start time, s.
    to : array_like, shape (n,)
        Final A (positive).
    duration : float, optional
        Ramp length, s (ramp only).
    """

    def __init__(self, kind: str, at: float, to, duration: float | None = None):
        if kind not in ("step", "ramp"):
            raise ModelError(f"input_scaling_change kind must be 'step' or 'ramp', got {kind!r}")
        if not (math.isfinite(at) and at >= 0):
            raise ModelError(f"input_scaling_change at must be finite and >= 0, got {at}")
        self.kind = kind
        self.at = float(at)
        self.to = np.array(to, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.to)) or np.any(self.to <= 0):
            raise ModelError(
                f"input_scaling_change to must be finite and positive, got {self.to.tolist()}"
            )
        if kind == "ramp":
            if duration is None or not (math.isfinite(duration) and duration > 0):
                raise ModelError(
                    f"input_scaling_change ramp duration must be positive, got {duration}"
                )
            self.duration = float(duration)
        else:
            self.duration = 0.0
        self.code = K.A_STEP if kind == "step" else K.A_RAMP

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Where A(t) is not smooth: the step time, or the ramp's start and end."""
        return (self.at,) if self.kind == "step" else (self.at, self.at + self.duration)

    def __call__(self, t: float, A0: np.ndarray) -> np.ndarray:
        """A(t) for the value A0 before the change
        (:func:`~adaptarm.plants.kernels.input_scaling_at`)."""
        out = np.empty(self.to.shape[0])
        K.input_scaling_at(
            float(t), np.asarray(A0, float), self.code, self.at, self.to, self.duration, out
        )
        return out


class Disturbance:
    """An additive joint torque d(t) (N m), Eq. (4) with faults.

    ``"sine"``: d_i(t) = amplitude_i sin(2 pi frequency t); ``"constant"``: d = amplitude.
    """

    def __init__(self, kind: str, amplitude, frequency: float | None = None):
        if kind not in ("sine", "constant"):
            raise ModelError(f"disturbance kind must be 'sine' or 'constant', got {kind!r}")
        self.kind = kind
        self.amplitude = np.array(amplitude, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.amplitude)):
            raise ModelError("disturbance amplitude must be finite")
        if kind == "sine":
            if frequency is None or not (math.isfinite(frequency) and frequency > 0):
                raise ModelError(f"disturbance frequency must be positive, got {frequency}")
            self.omega = 2.0 * math.pi * float(frequency)
        else:
            self.omega = 0.0
        self.code = K.D_SINE if kind == "sine" else K.D_CONSTANT

    def __call__(self, t: float) -> np.ndarray:
        """d(t) (:func:`~adaptarm.plants.kernels.disturbance`)."""
        out = np.empty(self.amplitude.shape[0])
        K.disturbance(float(t), self.code, self.amplitude, self.omega, out)
        return out


class FaultyPlant(Plant):
    """A plant with actuator faults: torque limits, a drifting A(t) and a disturbance d(t).

    q'' = plant.acceleration(t, q, q', (A(t) sat(tau) + d(t)) / A0), which is Eq. (4) with
    faults for any wrapped plant whose own input scaling is the constant A0.

    Parameters
    ----------
    plant : Plant
        The fault-free physics (its ``input_scaling`` is A0, the value before any change).
    torque_limit : array_like, shape (n,), optional
        |tau_i| is clipped to ``torque_limit[i]`` before it reaches the actuator.
    disturbance : Disturbance, optional
    input_scaling_change : InputScalingChange, optional
    """

    def __init__(
        self, plant: Plant, *, torque_limit=None, disturbance=None, input_scaling_change=None
    ):
        self.plant = plant
        self.model = getattr(plant, "model", None)
        self.dof = n = plant.dof
        self.input_scaling = np.asarray(plant.input_scaling, float)
        self.torque_limit = (
            None if torque_limit is None else limit_vector("torque_limit", torque_limit, n)
        )
        if disturbance is not None and disturbance.amplitude.shape != (n,):
            raise ModelError(f"disturbance amplitude must have {n} entries")
        if input_scaling_change is not None and input_scaling_change.to.shape != (n,):
            raise ModelError(f"input_scaling_change to must have {n} entries")
        self.disturbance = disturbance
        self.input_scaling_change = input_scaling_change
        self._act = self.actuator_arrays()
        self._t_A: float | None = None
        self._w = np.empty(n)

    def kernel_support(self) -> str | None:
        """The faults are kernels; the whole plant is when the wrapped physics is."""
        ask = getattr(self.plant, "kernel_support", None)
        if ask is None:
            return f"plant {type(self.plant).__name__} declares no compiled kernels"
        return ask()

    @property
    def kernel_model(self):
        return self.plant.kernel_model

    def actuator_arrays(self) -> dict:
        """The actuator faults as the arguments of
        :func:`~adaptarm.plants.kernels.actuator_torque` (A0 and the A(t), sat, d(t) settings)."""
        ch, dist = self.input_scaling_change, self.disturbance
        a = K.plant_arrays(
            np.zeros(0),
            self.input_scaling,
            torque_limit=self.torque_limit,
            a_kind=K.A_CONSTANT if ch is None else ch.code,
            a_at=0.0 if ch is None else ch.at,
            a_to=None if ch is None else ch.to,
            a_duration=0.0 if ch is None else ch.duration,
            d_kind=K.D_NONE if dist is None else dist.code,
            d_amplitude=None if dist is None else dist.amplitude,
            d_omega=0.0 if dist is None else dist.omega,
        )
        return {
            f: getattr(a, f)
            for f in (
                "A0",
                "torque_limit",
                "a_kind",
                "a_at",
                "a_to",
                "a_duration",
                "d_kind",
                "d_amplitude",
                "d_omega",
            )
        }

    def arrays(self, kernel_model=None) -> K.PlantArrays:
        """The wrapped plant's arrays with the actuator faults in place of its constant A."""
        return self.plant.arrays(kernel_model)._replace(**self._act)

    @property
    def payload(self):
        """The wrapped plant's payload (None: none)."""
        return self.plant.payload

    @payload.setter
    def payload(self, value):
        raise AttributeError("a FaultyPlant's payload is its plant's: set it there")

    @property
    def payload_kernels(self) -> bool:
        return self.plant.payload_kernels

    @payload_kernels.setter
    def payload_kernels(self, value):
        raise AttributeError("a FaultyPlant's payload_kernels is its plant's: set it there")

    def piece(self, a: float, b: float) -> FaultyPlant:
        """This plant on one integration interval [a, b] that contains no breakpoint inside.

        A step of A is resolved by the interval's midpoint, so that integrator stages evaluated
        at the interval's ends (RK4's last stage at b, say) see the value that holds inside it,
        as a real actuator whose gain changes at the start of a sample period would; the
        wrapped plant is its own piece (a payload decided the same way).
        """
        change = self.input_scaling_change
        step = change is not None and change.kind == "step"
        inner = self.plant.piece(a, b)
        if not step and inner is self.plant:
            return self
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.plant = inner
        if step:
            out._t_A = 0.5 * (a + b)
        return out

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """sat(tau): the torque the actuator actually produces (before A); tau of shape (n,)
        or a series (N, n), clipped sample by sample."""
        if self.torque_limit is None:
            return tau
        tau = np.ascontiguousarray(tau, dtype=float)
        out = np.empty_like(tau)
        limit = self._act["torque_limit"]
        for row, row_out in zip(tau.reshape(-1, self.dof), out.reshape(-1, self.dof), strict=True):
            K.saturate(row, limit, row_out)
        return out

    def input_scaling_at(self, t: float) -> np.ndarray:
        a = self._act
        out = np.empty(self.dof)
        K.input_scaling_at(
            float(t) if self._t_A is None else self._t_A,
            a["A0"],
            a["a_kind"],
            a["a_at"],
            a["a_to"],
            a["a_duration"],
            out,
        )
        return out

    def joint_torque(self, t: float, tau: np.ndarray) -> np.ndarray:
        """u = A(t) sat(tau) + d(t) (:func:`~adaptarm.plants.kernels.actuator_torque`)."""
        a = self._act
        t = float(t)
        u = np.empty(self.dof)
        K.actuator_torque(
            t,
            t if self._t_A is None else self._t_A,
            np.asarray(tau, float),
            a["A0"],
            a["torque_limit"],
            a["a_kind"],
            a["a_at"],
            a["a_to"],
            a["a_duration"],
            a["d_kind"],
            a["d_amplitude"],
            a["d_omega"],
            self._w,
            u,
        )
        return u

    def acceleration(self, t, q, qd, tau):
        return self.plant.acceleration_of_joint_torque(t, q, qd, self.joint_torque(t, tau))

    @property
    def breakpoints(self) -> tuple[float, ...]:
        extra = self.input_scaling_change.breakpoints if self.input_scaling_change else ()
        return tuple(sorted({*self.plant.breakpoints, *extra}))


#: the noise of the last runs drawn up front: (seed, rows, n, position, velocity) -> (Zq, Zqd).
#: A run with the seed and length of one before it (an optimiser's loop over the gains of one
#: noisy scenario) copies them instead of drawing them again (20,000 normals of a 5 s run at
#: 1 kHz take about 0.2 ms; a copy a tenth of that); each run gets arrays of its own. At most
#: ``NOISE_KEPT_BYTES`` in all, none over a quarter of it
NOISE_KEPT_BYTES = 32 * 2**20
_NOISE = Recent(NOISE_KEPT_BYTES, size=lambda Z: Z[0].nbytes + Z[1].nbytes)


def _run_noise(seed: int, rows: int, n: int, position: bool, velocity: bool):
    """:func:`~adaptarm.plants.kernels.draw_noise` of ``default_rng(seed)`` for a run of
    ``rows`` samples (none drawn for ``rows`` 0), remembered (:data:`_NOISE`)."""
    if rows <= 0 or not (position or velocity):
        return K.draw_noise(None, max(rows, 0), n, position, velocity)
    key = (seed, rows, n, position, velocity)
    kept = _NOISE.get(key)
    if kept is not None:
        return kept[0].copy(), kept[1].copy()
    Zq, Zqd = K.draw_noise(np.random.default_rng(seed), rows, n, position, velocity)
    if Zq.nbytes + Zqd.nbytes <= NOISE_KEPT_BYTES // 4:
        _NOISE.put(key, (Zq.copy(), Zqd.copy()))
    return Zq, Zqd


class Sensor:
    """The measurement a sampled-data controller gets at each sample (see the module notes).

    Parameters
    ----------
    dof : int
    period : float
        Sample period h, s (used by the differentiated velocity).
    position_noise, velocity_noise : float
        Standard deviations of the Gaussian noise, rad and rad/s.
    seed : int
        Seed of the :class:`numpy.random.Generator` (the same seed gives the same noise).
    encoder_counts : int, optional
        Counts per revolution; quantises q_m to 2 pi / encoder_counts.
    velocity : {"measured", "differentiated"}
        Where qd_m comes from: the (noisy) velocity, or the backward difference of q_m.
    delay_samples : int
        The controller sees the measurement taken ``delay_samples`` samples earlier (the first
        measurement until then).

    Notes
    -----
    Call :meth:`measure` exactly once per sample, in time order; :meth:`reset` starts over.
    The differentiated velocity of the first sample is 0 (no earlier position).
    """

    def __init__(
        self,
        dof: int,
        period: float,
        *,
        position_noise=0.0,
        velocity_noise=0.0,
        seed=0,
        encoder_counts=None,
        velocity="measured",
        delay_samples=0,
    ):
        if velocity not in ("measured", "differentiated"):
            raise ModelError(f"velocity must be 'measured' or 'differentiated', got {velocity!r}")
        for name, v in (("position_noise", position_noise), ("velocity_noise", velocity_noise)):
            if not (math.isfinite(v) and v >= 0):
                raise ModelError(f"{name} must be finite and >= 0, got {v}")
        if encoder_counts is not None and not (
            int(encoder_counts) == encoder_counts and encoder_counts > 0
        ):
            raise ModelError(
                f"encoder_counts must be a positive whole number, got {encoder_counts}"
            )
        if not (int(delay_samples) == delay_samples and delay_samples >= 0):
            raise ModelError(f"delay_samples must be a whole number >= 0, got {delay_samples}")
        self.dof = dof
        self.period = float(period)
        self.position_noise = float(position_noise)
        self.velocity_noise = float(velocity_noise)
        self.seed = int(seed)
        self.resolution = None if encoder_counts is None else 2.0 * math.pi / int(encoder_counts)
        self.velocity = velocity
        self.delay_samples = int(delay_samples)
        self.reset()

    def kernel_support(self) -> str | None:
        """None: the sensor is one kernel (:func:`~adaptarm.plants.kernels.sensor_measure`)."""
        return None

    #: samples of noise drawn at a time by :meth:`measure`
    _CHUNK = 1024

    def _draws(self) -> tuple[bool, bool]:
        """Which noise this sensor draws per sample: (position, velocity)."""
        return bool(self.position_noise), bool(self.velocity_noise) and self.velocity == "measured"

    def arrays(self, n_samples: int) -> K.SensorArrays:
        """The arguments of :func:`~adaptarm.plants.kernels.sensor_measure` for a run of
        ``n_samples`` + 1 samples from a reset: settings, fresh state, and the run's noise drawn
        up front from ``default_rng(seed)`` (the numbers :meth:`measure` would draw)."""
        n = self.dof
        rows = int(n_samples) + 1
        Zq, Zqd = _run_noise(self.seed, rows, n, *self._draws())
        return K.sensor_arrays(
            n,
            Zq,
            Zqd,
            position_noise=self.position_noise,
            velocity_noise=self.velocity_noise,
            resolution=0.0 if self.resolution is None else self.resolution,
            differentiated=self.velocity == "differentiated",
            period=self.period,
            delay_samples=self.delay_samples,
        )

    @property
    def ideal(self) -> bool:
        """True when the sensor returns the true state unchanged."""
        return (
            self.position_noise == 0
            and self.velocity_noise == 0
            and self.resolution is None
            and self.velocity == "measured"
            and self.delay_samples == 0
        )

    def reset(self) -> None:
        """Back to the state before the first sample (same noise sequence again)."""
        # default_rng(seed), made by the first measure() that draws noise
        self.rng: np.random.Generator | None = None
        self._state = self.arrays(-1)  # settings and fresh state; noise is drawn in chunks
        self._k = 0
        self._j = 0
        self._rows = 0

    def measure(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_m, qd_m) for the current sample, from the true (q, qd)
        (:func:`~adaptarm.plants.kernels.sensor_measure`)."""
        n = self.dof
        st = self._state
        if self._j == self._rows and any(self._draws()):
            # the next rows of the one noise stream (chunked draws equal one long draw)
            if self.rng is None:
                self.rng = np.random.default_rng(self.seed)
            Zq, Zqd = K.draw_noise(self.rng, self._CHUNK, n, *self._draws())
            st = self._state = st._replace(Zq=Zq, Zqd=Zqd)
            self._j, self._rows = 0, self._CHUNK
        q_m = np.empty(n)
        qd_m = np.empty(n)
        K.sensor_measure(
            np.asarray(q, float),
            np.asarray(qd, float),
            self._k,
            st.Zq,
            st.Zqd,
            self._j,
            st.position_noise,
            st.velocity_noise,
            st.resolution,
            st.differentiated,
            st.period,
            st.buf,
            st.q_prev,
            q_m,
            qd_m,
        )
        self._k += 1
        self._j += 1
        return q_m, qd_m

    def describe(self) -> dict:
        """Settings of the sensor, for the result's solver statistics."""
        return {
            "position_noise": self.position_noise,
            "velocity_noise": self.velocity_noise,
            "seed": self.seed,
            "resolution": self.resolution,
            "velocity": self.velocity,
            "delay_samples": self.delay_samples,
        }


__all__ = ["FaultyPlant", "Sensor", "Disturbance", "InputScalingChange"]
