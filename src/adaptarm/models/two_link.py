"""The paper's planar two-link arm (Section 4, Eq. 25, Table 1).

The equations are written once, as scalar kernels (``two_link_*``) that run both as plain Python
on NumPy arrays and unchanged under a compiler (they use only indexing and ``math``). The
:class:`TwoLinkPlanar` model calls them; compiled closed loops call the very same functions.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from .._libm import sincos
from ..errors import ModelError
from .base import RobotModel

#: True parameters of the paper, Table 1: P = [P1, ..., P8].
PAPER_PARAMETERS = (1.66, 0.42, 0.63, 3.75, 1.25, 0.42, 0.63, 1.25)

#: A physical arm that realises PAPER_PARAMETERS exactly (reduced gravity; see the theory
#: page, "The payload").
PAPER_PHYSICAL = dict(
    l1=1.0, lc1=0.2, m1=4.2, I1=0.022, lc2=0.6, m2=1.05, I2=0.042, g=1.25 / 0.63, l2=1.2
)


# ----------------------------------------------------------------------------- scalar kernels
# (the ``*_at`` pieces are registered with Numba so that the compiled kernels may call them;
# in plain Python they are the functions themselves. They are compiled as calls, which LLVM
# inlines, not inlined by Numba: inlining a registered function has Numba rerun its dead-code
# elimination over the whole calling function, about 1 s of the compiled loop's compile)
def two_link_mass_matrix(q, P, out):
    """D(q) of Eq. (25) into ``out`` (2, 2): [[P1 + 2 P3 c2, P2 + P3 c2], [P6 + P7 c2, P6]]."""
    return two_link_mass_at(math.cos(q[1]), P, out)


@register_jitable
def two_link_mass_at(c2, P, out):
    """D(q) of Eq. (25) from c2 = cos q2 (the equation of :func:`two_link_mass_matrix`)."""
    out[0, 0] = P[0] + 2.0 * P[2] * c2
    out[0, 1] = P[1] + P[2] * c2
    out[1, 0] = P[5] + P[6] * c2
    out[1, 1] = P[5]
    return out


def two_link_coriolis_matrix(q, qd, P, out):
    """Christoffel C(q, q') of Eq. (25) into ``out`` (2, 2)."""
    return two_link_coriolis_at(math.sin(q[1]), qd, P, out)


@register_jitable
def two_link_coriolis_at(s2, qd, P, out):
    """C(q, q') of Eq. (25) from s2 = sin q2 (the equation of :func:`two_link_coriolis_matrix`)."""
    out[0, 0] = -P[2] * qd[1] * s2
    out[0, 1] = -P[2] * (qd[0] + qd[1]) * s2
    out[1, 0] = P[6] * qd[0] * s2
    out[1, 1] = 0.0
    return out


def two_link_gravity(q, P, out):
    """G(q) of Eq. (25) into ``out`` (2,): [P4 c1 + P5 c12, P8 c12]."""
    return two_link_gravity_at(math.cos(q[0]), math.cos(q[0] + q[1]), P, out)


@register_jitable
def two_link_gravity_at(c1, c12, P, out):
    """G(q) of Eq. (25) from c1 = cos q1, c12 = cos(q1 + q2) (the equation of
    :func:`two_link_gravity`)."""
    out[0] = P[3] * c1 + P[4] * c12
    out[1] = P[7] * c12
    return out


def two_link_dynamics(q, qd, P, D, Cm, G):
    """D(q), C(q, q') and G(q) of Eq. (25) into ``D``, ``Cm``, ``G`` with each sine and cosine
    taken once (sin and cos of q1 and of q2 each in one :func:`adaptarm._libm.sincos`, and
    cos(q1 + q2) = c1 c2 - s1 s2 from them): what the plant of Eq. (4) needs at every
    evaluation."""
    s1, c1 = sincos(q[0])
    s2, c2 = sincos(q[1])
    two_link_mass_at(c2, P, D)
    two_link_coriolis_at(s2, qd, P, Cm)
    two_link_gravity_at(c1, c1 * c2 - s1 * s2, P, G)


def two_link_regressor(q, qd, qr_d, qr_dd, out):
    """Row-decoupled regressor Psi of Eqs. (5)-(7) for the two-link arm into ``out`` (2, 8).

    Row 1: [qr1'', qr2'', beta, c1, c12, 0, 0, 0]; row 2: [0, 0, 0, 0, 0, qr1'' + qr2'', gamma,
    c12] with beta = (2 qr1'' + qr2'') c2 - (q2' qr1' + (q1' + q2') qr2') s2 and
    gamma = qr1'' c2 + q1' qr1' s2.
    """
    c1 = math.cos(q[0])
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c12 = math.cos(q[0] + q[1])
    a1 = qr_dd[0]
    a2 = qr_dd[1]
    out[0, 0] = a1
    out[0, 1] = a2
    out[0, 2] = (2.0 * a1 + a2) * c2 - (qd[1] * qr_d[0] + (qd[0] + qd[1]) * qr_d[1]) * s2
    out[0, 3] = c1
    out[0, 4] = c12
    out[0, 5] = 0.0
    out[0, 6] = 0.0
    out[0, 7] = 0.0
    out[1, 0] = 0.0
    out[1, 1] = 0.0
    out[1, 2] = 0.0
    out[1, 3] = 0.0
    out[1, 4] = 0.0
    out[1, 5] = a1 + a2
    out[1, 6] = a1 * c2 + qd[0] * qr_d[0] * s2
    out[1, 7] = c12
    return out


# ----------------------------------------------------------------------------------- the model
#: the names of the entries of P, P1 ... P8
_NAMES = tuple(f"P{j}" for j in range(1, 9))


class TwoLinkPlanar(RobotModel):
    """Planar two-link arm of the paper's Section 4.

    Parameters
    ----------
    parameters : array_like, shape (8,), optional
        Row-decoupled P = [P1..P8] of Eq. (25); default the paper's Table 1 values. Physical
        consistency is required: P6 = P2, P7 = P3, P8 = P5 (the duplicates of the row
        decoupling), and D(q) positive definite for every q.
    physical : dict, optional
        The link data the parameters came from (``l1, lc1, m1, I1, lc2, m2, I2, g`` in SI units,
        and optionally the second link's length ``l2``), kept for plants that need geometry
        (MuJoCo). Use :meth:`from_physical` to build from them.

    Examples
    --------
    >>> arm = TwoLinkPlanar()                 # the paper's arm
    >>> arm.regressor(q, qd, qr_d, qr_dd) @ arm.parameters   # = D qr'' + C qr' + G
    """

    name = "two-link-paper"

    def __init__(self, parameters=PAPER_PARAMETERS, *, physical: dict | None = None):
        P = np.array(parameters, dtype=float).reshape(-1)
        if P.shape != (8,):
            raise ModelError(f"two-link model: parameters must have 8 entries, got {P.size}")
        if not np.all(np.isfinite(P)):
            raise ModelError("two-link model: parameters must be finite")
        for dup, orig in ((5, 1), (6, 2), (7, 4)):
            if not math.isclose(P[dup], P[orig], rel_tol=1e-9, abs_tol=1e-12):
                raise ModelError(
                    f"two-link model: P{dup + 1} must equal P{orig + 1} (the same physical "
                    f"parameter, duplicated by the row decoupling), got {P[dup]} and {P[orig]}"
                )
        # D(q) > 0 for all q2: P1 > 2|P3| and det = P1 P2 - P2^2 - P3^2 cos^2 q2 > 0.
        if not (P[0] > 2 * abs(P[2]) and P[1] > 0 and P[0] * P[1] - P[1] ** 2 - P[2] ** 2 > 0):
            raise ModelError("two-link model: parameters do not give a positive definite D(q)")
        P.setflags(write=False)
        self._P = P
        self.physical = dict(physical) if physical is not None else None

    @classmethod
    def from_physical(cls, *, l1, lc1, m1, I1, lc2, m2, I2, g=9.81, l2=None):
        """Build from link data (SI units): lengths, centres of mass, masses, inertias, g.

        P1 = I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2), P2 = I2 + m2 lc2^2, P3 = m2 l1 lc2,
        P4 = (m1 lc1 + m2 l1) g, P5 = m2 lc2 g, and P6 = P2, P7 = P3, P8 = P5.
        """
        vals = dict(l1=l1, lc1=lc1, m1=m1, I1=I1, lc2=lc2, m2=m2, I2=I2, g=g)
        for key, val in vals.items():
            if not (isinstance(val, (int, float)) and math.isfinite(val)):
                raise ModelError(f"two-link model: {key} must be a finite number, got {val!r}")
        for key in ("l1", "m1", "m2", "lc2"):
            if vals[key] <= 0:
                raise ModelError(f"two-link model: {key} must be positive, got {vals[key]}")
        for key in ("I1", "I2", "lc1"):
            if vals[key] < 0:
                raise ModelError(f"two-link model: {key} must be non-negative, got {vals[key]}")
        P1 = I1 + I2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2)
        P2 = I2 + m2 * lc2**2
        P3 = m2 * l1 * lc2
        P4 = (m1 * lc1 + m2 * l1) * g
        P5 = m2 * lc2 * g
        vals["l2"] = float(l2) if l2 is not None else 2.0 * lc2
        return cls((P1, P2, P3, P4, P5, P2, P3, P5), physical=vals)

    @classmethod
    def paper(cls) -> TwoLinkPlanar:
        """The paper's arm with its physical realisation (reduced gravity g = 1.25/0.63)."""
        return cls.from_physical(**PAPER_PHYSICAL)

    dof = 2
    blocks = (slice(0, 5), slice(5, 8))

    @property
    def parameters(self) -> np.ndarray:
        return self._P

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return _NAMES

    @property
    def shared_parameters(self) -> tuple[tuple[int, ...], ...]:
        """P2/P6, P3/P7 and P5/P8 (0-based (1, 5), (2, 6), (4, 7)) are one physical parameter."""
        return ((1, 5), (2, 6), (4, 7))

    def regressor_into(self, q, qd, qr_d, qr_dd, out):
        return two_link_regressor(q, qd, qr_d, qr_dd, out)

    # ------------------------------------------------------------------------------ payload
    def _link_data(self) -> dict:
        """The physical link data (the paper's realisation for the paper's P given alone)."""
        if self.physical is not None:
            return self.physical
        if np.allclose(self._P, PAPER_PARAMETERS, rtol=0.0, atol=1e-15):
            return dict(PAPER_PHYSICAL)
        raise ModelError(
            "two-link model: a payload needs the arm's link data (l1, g): build "
            "it with TwoLinkPlanar.from_physical"
        )

    def payload_delta(self, payload) -> np.ndarray:
        """dP of a payload on link 2, linear in its inertial parameters.

        For a :class:`~adaptarm.models.payload.Payload` with m, m c_x and I_zz at the link
        frame's origin, link 2's m2 -> m2 + m, m2 lc2 -> m2 lc2 + m c_x, J2 = I2 + m2 lc2^2 -> J2 +
        I_zz, so with P1 = J1 + m2 l1^2 + J2, P2 = J2, P3 = l1 m2 lc2, P4 = g (m1 lc1 + m2 l1),
        P5 = g m2 lc2:
        dP = [m l1^2 + I_zz, I_zz, l1 m c_x, g l1 m, g m c_x] and the same for P6, P7, P8.
        """
        phys = self._link_data()
        m, h, J = payload.planar("the two-link arm")
        l1, g = float(phys["l1"]), float(phys["g"])
        d2, d3, d5 = J, l1 * h, g * h
        return np.array([m * l1**2 + J, d2, d3, g * l1 * m, d5, d2, d3, d5])

    def payload_parameters(self, payload) -> np.ndarray:
        """P' = P + dP with a payload on link 2 (:meth:`payload_delta`)."""
        return self._P + self.payload_delta(payload)

    def with_payload(self, payload) -> TwoLinkPlanar:
        """The arm with the payload rigidly attached to link 2: parameters P + dP, link data
        m2, lc2, I2 of the combined link 2 (for plants that need the geometry)."""
        phys = dict(self._link_data())
        m, h, J = payload.planar("the two-link arm")
        m2, lc2, I2 = float(phys["m2"]), float(phys["lc2"]), float(phys["I2"])
        m2n = m2 + m
        lc2n = (m2 * lc2 + h) / m2n
        phys.update(m2=m2n, lc2=lc2n, I2=max(0.0, I2 + m2 * lc2**2 + J - m2n * lc2n**2))
        phys.setdefault("l2", 2.0 * lc2)
        return TwoLinkPlanar(self.payload_parameters(payload), physical=phys)

    def mass_matrix(self, q):
        return two_link_mass_matrix(np.asarray(q, float), self._P, np.empty((2, 2)))

    def coriolis_matrix(self, q, qd):
        return two_link_coriolis_matrix(
            np.asarray(q, float), np.asarray(qd, float), self._P, np.empty((2, 2))
        )

    def gravity(self, q):
        return two_link_gravity(np.asarray(q, float), self._P, np.empty(2))

    def regressor(self, q, qd, qr_d, qr_dd):
        return two_link_regressor(
            np.asarray(q, float),
            np.asarray(qd, float),
            np.asarray(qr_d, float),
            np.asarray(qr_dd, float),
            np.empty((2, 8)),
        )
