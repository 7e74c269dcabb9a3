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
"""

from __future__ import annotations

import copy
import math

import numpy as np

from ..control.gains import positive_vector
from ..errors import ModelError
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
            raise ModelError(f"input_scaling_change to must be finite and positive, got {self.to.tolist()}")
        if kind == "ramp":
            if duration is None or not (math.isfinite(duration) and duration > 0):
                raise ModelError(f"input_scaling_change ramp duration must be positive, got {duration}")
            self.duration = float(duration)
        else:
            self.duration = 0.0

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Where A(t) is not smooth: the step time, or the ramp's start and end."""
        return (self.at,) if self.kind == "step" else (self.at, self.at + self.duration)

    def __call__(self, t: float, A0: np.ndarray) -> np.ndarray:
        if t < self.at:
            return A0
        if self.kind == "step" or t >= self.at + self.duration:
            return self.to
        s = (t - self.at) / self.duration
        return A0 + s * (self.to - A0)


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

    def __call__(self, t: float) -> np.ndarray:
        if self.kind == "constant":
            return self.amplitude
        return self.amplitude * math.sin(self.omega * t)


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

    def __init__(self, plant: Plant, *, torque_limit=None, disturbance=None, input_scaling_change=None):
        self.plant = plant
        self.model = getattr(plant, "model", None)
        self.dof = n = plant.dof
        self.input_scaling = np.asarray(plant.input_scaling, float)
        self.torque_limit = None if torque_limit is None else positive_vector("torque_limit", torque_limit, n)
        if disturbance is not None and disturbance.amplitude.shape != (n,):
            raise ModelError(f"disturbance amplitude must have {n} entries")
        if input_scaling_change is not None and input_scaling_change.to.shape != (n,):
            raise ModelError(f"input_scaling_change to must have {n} entries")
        self.disturbance = disturbance
        self.input_scaling_change = input_scaling_change
        self._A0_inv = 1.0 / self.input_scaling
        self._A_piece = None

    def piece(self, a: float, b: float) -> "FaultyPlant":
        """This plant on one integration interval [a, b] that contains no breakpoint inside.

        A step of A is resolved by the interval's midpoint, so that integrator stages evaluated
        at the interval's ends (RK4's last stage at b, say) see the value that holds inside it,
        as a real actuator whose gain changes at the start of a sample period would.
        """
        change = self.input_scaling_change
        if change is None or change.kind != "step":
            return self
        out = copy.copy(self)
        out._A_piece = change(0.5 * (a + b), self.input_scaling)
        return out

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """sat(tau): the torque the actuator actually produces (before A)."""
        if self.torque_limit is None:
            return tau
        return np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit)

    def input_scaling_at(self, t: float) -> np.ndarray:
        if self._A_piece is not None:
            return self._A_piece
        if self.input_scaling_change is None:
            return self.input_scaling
        return self.input_scaling_change(t, self.input_scaling)

    def acceleration(self, t, q, qd, tau):
        u = self.input_scaling_at(t) * self.saturate(tau)
        if self.disturbance is not None:
            u = u + self.disturbance(t)
        return self.plant.acceleration(t, q, qd, u * self._A0_inv)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        extra = self.input_scaling_change.breakpoints if self.input_scaling_change else ()
        return tuple(sorted({*self.plant.breakpoints, *extra}))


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
        self, dof: int, period: float, *, position_noise=0.0, velocity_noise=0.0, seed=0,
        encoder_counts=None, velocity="measured", delay_samples=0,
    ):
        if velocity not in ("measured", "differentiated"):
            raise ModelError(f"velocity must be 'measured' or 'differentiated', got {velocity!r}")
        for name, v in (("position_noise", position_noise), ("velocity_noise", velocity_noise)):
            if not (math.isfinite(v) and v >= 0):
                raise ModelError(f"{name} must be finite and >= 0, got {v}")
        if encoder_counts is not None and not (int(encoder_counts) == encoder_counts and encoder_counts > 0):
            raise ModelError(f"encoder_counts must be a positive whole number, got {encoder_counts}")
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

    @property
    def ideal(self) -> bool:
        """True when the sensor returns the true state unchanged."""
        return (
            self.position_noise == 0 and self.velocity_noise == 0 and self.resolution is None
            and self.velocity == "measured" and self.delay_samples == 0
        )

    def reset(self) -> None:
        """Back to the state before the first sample (same noise sequence again)."""
        self.rng = np.random.default_rng(self.seed)
        d = self.delay_samples + 1
        self._buf = np.zeros((d, 2, self.dof))
        self._k = 0
        self._q_prev = None

    def measure(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_m, qd_m) for the current sample, from the true (q, qd)."""
        n = self.dof
        q_m = np.array(q, dtype=float)
        if self.position_noise:
            q_m += self.rng.normal(0.0, self.position_noise, n)
        if self.resolution is not None:
            q_m = self.resolution * np.round(q_m / self.resolution)
        if self.velocity == "measured":
            qd_m = np.array(qd, dtype=float)
            if self.velocity_noise:
                qd_m += self.rng.normal(0.0, self.velocity_noise, n)
        else:
            qd_m = np.zeros(n) if self._q_prev is None else (q_m - self._q_prev) / self.period
            self._q_prev = q_m
        d = self.delay_samples
        if d == 0:
            self._k += 1
            return q_m, qd_m
        slot = self._k % (d + 1)
        self._buf[slot, 0] = q_m
        self._buf[slot, 1] = qd_m
        src = 0 if self._k < d else (self._k - d) % (d + 1)
        self._k += 1
        return self._buf[src, 0].copy(), self._buf[src, 1].copy()

    def describe(self) -> dict:
        """Settings of the sensor, for the result's solver statistics."""
        return {
            "position_noise": self.position_noise, "velocity_noise": self.velocity_noise,
            "seed": self.seed, "resolution": self.resolution, "velocity": self.velocity,
            "delay_samples": self.delay_samples,
        }


__all__ = ["FaultyPlant", "Sensor", "Disturbance", "InputScalingChange"]
