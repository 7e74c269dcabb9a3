r"""Robust modifications of the adaptation law, Eq. (23), against parameter drift.

Plain gradient adaptation :math:`\dot{\hat P} = \Gamma\Psi^T r` keeps P_hat bounded only for
the ideal plant: with a bounded disturbance or unmodelled dynamics and without persistent
excitation, P_hat can drift without bound (Ioannou & Kokotovic 1984; the paper names
sigma-modification as the remedy). Each modification here changes Eq. (23) to

.. math:: \dot{\hat P} = \mathrm{Proj}\left(\Gamma\left[\Psi^T r_a - \ell(r, \hat P)\right]\right)

where r_a is the error that drives adaptation (r, or r through a dead zone), l a leakage term
and Proj a projection; :class:`AdaptiveController` applies them (``robust=``). The equations
themselves are kernels (:func:`adaptarm.control.kernels.adaptive_law`, ``project_rate``,
``clip_box``, ``dead_zone_error``); each modification here validates its settings and packs
them for the kernels (:meth:`RobustModification.arrays`).

Which one, and its reference:

- :class:`SigmaModification`: l = sigma (P_hat - P_hat0). P. A. Ioannou and P. V. Kokotovic,
  "Instability analysis and improvement of robustness of adaptive control", Automatica 20(5),
  1984 (fixed sigma; their leakage is towards 0, here towards the prior P_hat(0), which is the
  same law with P_hat(0) = 0).
- :class:`EModification`: l = nu |r| (P_hat - P_hat0). K. S. Narendra and A. M. Annaswamy, "A new
  adaptive law for robust adaptation without persistent excitation", IEEE TAC 32(2), 1987.
- :class:`BoxProjection`: P_hat kept in lower <= P_hat <= upper. In continuous time the standard
  projection operator (J.-B. Pomet and L. Praly, IEEE TAC 37(6), 1992; P. A. Ioannou and J. Sun,
  Robust Adaptive Control, Prentice Hall, 1996): a component at its bound stops moving outwards,
  exact for diagonal Gamma (required). In a sampled-data controller the Euler update is followed
  by a clip to the box (:meth:`BoxProjection.project`), so the box holds at every sample.
- :class:`DeadZone`: r_a,i = r_i - w_i sat(r_i / w_i), no adaptation while |r_i| <= w_i, a
  continuous dead zone (B. B. Peterson and K. S. Narendra, "Bounded error adaptive control",
  IEEE TAC 27(6), 1982; J.-J. E. Slotine and W. Li, Applied Nonlinear Control, Prentice Hall,
  1991, chapter 8 on robust adaptation).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ModelError
from . import kernels as kn


class RobustModification:
    """Base of the modifications of Eq. (23); subclasses set ``kind`` and ``code`` (the
    :data:`~adaptarm.control.kernels.LawArrays` ``robust`` code) and pack their settings."""

    kind = "none"
    #: the kernel code of this modification (None: no kernel, refused by the law)
    code: int | None = None

    def arrays(self, n: int, p: int) -> dict:
        """The :data:`~adaptarm.control.kernels.LawArrays` fields of this modification."""
        return {"robust": kn.ROBUST_NONE}

    def project(self, P_hat: np.ndarray) -> None:
        """Discrete-time projection of P_hat, in place, after a sampled update."""

    def check(self, p: int, P_hat0: np.ndarray, Gamma: np.ndarray) -> None:
        """Raise ModelError if the modification does not fit p parameters, P_hat(0) and Gamma."""

    def describe(self) -> dict:
        """Kind and settings, for results and reports."""
        return {"kind": self.kind}


class SigmaModification(RobustModification):
    """Fixed sigma-modification (Ioannou & Kokotovic 1984): l = sigma (P_hat - P_hat0).

    Parameters
    ----------
    sigma : float
        Leakage rate, 1/s (> 0).
    """

    kind = "sigma"
    code = kn.ROBUST_SIGMA

    def __init__(self, sigma: float):
        if not (math.isfinite(sigma) and sigma > 0):
            raise ModelError(f"robust sigma must be finite and positive, got {sigma}")
        self.sigma = float(sigma)

    def arrays(self, n, p):
        return {"robust": self.code, "robust_gain": self.sigma}

    def describe(self):
        return {"kind": self.kind, "sigma": self.sigma}


class EModification(RobustModification):
    """e-modification (Narendra & Annaswamy 1987): l = nu |r| (P_hat - P_hat0), |r| Euclidean.

    Parameters
    ----------
    nu : float
        Leakage gain, s/rad (> 0).
    """

    kind = "e-mod"
    code = kn.ROBUST_EMOD

    def __init__(self, nu: float):
        if not (math.isfinite(nu) and nu > 0):
            raise ModelError(f"robust nu must be finite and positive, got {nu}")
        self.nu = float(nu)

    def arrays(self, n, p):
        return {"robust": self.code, "robust_gain": self.nu}

    def describe(self):
        return {"kind": self.kind, "nu": self.nu}


class BoxProjection(RobustModification):
    """Projection of P_hat onto the box lower <= P_hat <= upper (Pomet & Praly 1992).

    In continuous time the outward component of the rate is scaled down linearly over a thin
    boundary layer inside the box (width ``layer`` times the box width) and vanishes on the
    boundary: the smooth (Lipschitz) projection operator, so the solution cannot leave the box
    and an adaptive integrator does not overshoot a discontinuous switch. For any P in the
    inner box, (P_hat - P)^T (projected rate - rate) <= 0, which keeps the Lyapunov argument
    of Eq. (A1). In sampled time P_hat is also clipped to the box after every update.

    Parameters
    ----------
    lower, upper : array_like, shape (p,)
        Bounds, one per parameter, lower < upper; P_hat(0) must lie in the box.
    layer : float, default 1e-3
        Boundary-layer width as a fraction of each side of the box.
    """

    kind = "projection"
    code = kn.ROBUST_PROJECTION

    def __init__(self, lower, upper, layer: float = 1e-3):
        self.lower = np.array(lower, dtype=float).reshape(-1)
        self.upper = np.array(upper, dtype=float).reshape(-1)
        if self.lower.shape != self.upper.shape:
            raise ModelError("robust lower and upper must have the same length")
        if not (np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))):
            raise ModelError("robust lower and upper must be finite")
        if np.any(self.lower >= self.upper):
            j = int(np.flatnonzero(self.lower >= self.upper)[0])
            raise ModelError(f"robust lower[{j}] must be below upper[{j}]")
        self._eps = layer * (self.upper - self.lower)

    def check(self, p, P_hat0, Gamma):
        if self.lower.shape != (p,):
            raise ModelError(f"robust lower and upper must have {p} entries, got {self.lower.size}")
        if np.any(P_hat0 < self.lower) or np.any(P_hat0 > self.upper):
            j = int(np.flatnonzero((P_hat0 < self.lower) | (P_hat0 > self.upper))[0])
            raise ModelError(
                f"initial_parameters[{j}] = {P_hat0[j]} lies outside the projection box"
            )
        if not np.all(Gamma == np.diag(np.diag(Gamma))):
            raise ModelError("robust projection needs a diagonal gamma")

    def project_rate(self, P_hat, rate):
        """The continuous-time projected rate (kernel ``project_rate``), a new array."""
        out = np.array(rate, dtype=float)
        kn.project_rate_jit(
            np.ascontiguousarray(P_hat, dtype=float), out, self.lower, self.upper, self._eps
        )
        return out

    def project(self, P_hat):
        """Clip P_hat to the box in place (kernel ``clip_box``)."""
        kn.clip_box_jit(P_hat, self.lower, self.upper)

    def arrays(self, n, p):
        return {"robust": self.code, "lower": self.lower, "upper": self.upper, "eps": self._eps}

    def describe(self):
        return {"kind": self.kind, "lower": self.lower.tolist(), "upper": self.upper.tolist()}


class DeadZone(RobustModification):
    """Continuous dead zone on r (Peterson & Narendra 1982): r_a = r - w sat(r / w).

    Parameters
    ----------
    width : float or array_like, shape (n,)
        w_i > 0, rad/s (the unit of r).
    """

    kind = "deadzone"
    code = kn.ROBUST_DEADZONE

    def __init__(self, width):
        self.width = np.array(width, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.width)) or np.any(self.width <= 0):
            raise ModelError(f"robust width must be finite and positive, got {self.width.tolist()}")

    def check(self, p, P_hat0, Gamma):
        pass

    def adaptation_error(self, r):
        """r_a = r - w sat(r / w) (kernel ``dead_zone_error``), a new array."""
        r = np.ascontiguousarray(r, dtype=float)
        out = np.empty_like(r)
        kn.dead_zone_error_jit(r, self.width, out)
        return out

    def arrays(self, n, p):
        return {"robust": self.code, "width": self.width}

    def describe(self):
        return {"kind": self.kind, "width": self.width.tolist()}


def make_robust(spec: dict | None, n: int) -> RobustModification | None:
    """Build a modification from a scenario table ``{kind = ..., <its key>}`` (None: none)."""
    if spec is None:
        return None
    kind = spec["kind"]
    if kind == "sigma":
        return SigmaModification(spec["sigma"])
    if kind == "e-mod":
        return EModification(spec["nu"])
    if kind == "projection":
        return BoxProjection(spec["lower"], spec["upper"])
    if kind == "deadzone":
        w = np.array(spec["width"], dtype=float).reshape(-1)
        if w.size not in (1, n):
            raise ModelError(f"robust width must be a number or have {n} entries")
        return DeadZone(np.broadcast_to(w, (n,)).copy())
    raise ModelError(f"unknown robust kind {kind!r}")


__all__ = [
    "RobustModification",
    "SigmaModification",
    "EModification",
    "BoxProjection",
    "DeadZone",
    "make_robust",
]
