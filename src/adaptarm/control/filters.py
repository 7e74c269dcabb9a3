r"""The filter H(s) that defines the composite error r, Eq. (2).

r = h^{-1} e with H(s) diagonal, strictly proper of relative degree one, exponentially stable and
with a stable inverse. Writing H_i^{-1}(s) = s + c_i + R_i(s) with R_i strictly proper,

    r_i = e_i' + c_i e_i + (R_i e_i),

where R_i is realised in state space (x_f' = A_f x_f + B_f e, y = C_f x_f), so neither r nor
q_r'' = q_d'' + c e' + C_f (A_f x_f + B_f e) needs the acceleration q''. The usual
H(s) = 1/(s + lambda) has c = lambda and no state: r = e' + lambda e.
"""

from __future__ import annotations

import numpy as np

from .._checks import all_positive, filled
from ..errors import ModelError


def _poly(name: str, coeffs) -> np.ndarray:
    arr = np.atleast_1d(np.array(coeffs, dtype=float))
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ModelError(f"filter {name} must be a non-empty list of finite coefficients")
    nz = np.flatnonzero(arr)
    if nz.size == 0:
        raise ModelError(f"filter {name} must not be the zero polynomial")
    return arr[nz[0] :]


class ErrorFilter:
    """Diagonal H(s) of Eq. (2), with its state-space remainder.

    Attributes
    ----------
    dof : int
        Number of channels n.
    c : ndarray, shape (n,)
        Constant terms of H_i^{-1}(s) = s + c_i + R_i(s).
    A_f, B_f, C_f : ndarray
        Block-diagonal realisation of the remainders R_i: shapes (m, m), (m, n), (n, m), where m
        is the total filter order (0 for first-order H).
    """

    def __init__(self, c, A_f=None, B_f=None, C_f=None, description: str = ""):
        self.c = np.array(c, dtype=float).reshape(-1)
        n = self.c.size
        self.dof = n
        self.A_f = np.zeros((0, 0)) if A_f is None else np.asarray(A_f, float)
        m = self.A_f.shape[0]
        self.B_f = np.zeros((m, n)) if B_f is None else np.asarray(B_f, float)
        self.C_f = np.zeros((n, m)) if C_f is None else np.asarray(C_f, float)
        self.A_f = np.ascontiguousarray(self.A_f.reshape(m, m))
        self.B_f = np.ascontiguousarray(self.B_f.reshape(m, n))
        self.C_f = np.ascontiguousarray(self.C_f.reshape(n, m))
        self.order = m
        self.description = description

    @classmethod
    def from_table(cls, table, dof: int | None = None) -> ErrorFilter:
        """The filter of a scenario's ``filter`` table: ``{"lambda": 5.0}`` (one or one per
        joint: :meth:`first_order`) or ``{"num": [...], "den": [...]}``
        (:meth:`transfer_functions`); ``dof`` for a single lambda."""
        if not hasattr(table, "keys"):
            raise ModelError(
                f"filter must be an ErrorFilter or a table such as "
                f"{{'lambda': 5.0}}, got {type(table).__name__}"
            )
        keys = set(table.keys())
        if keys <= {"lambda"}:
            return cls.first_order(table.get("lambda", 5.0), dof)
        if keys == {"num", "den"}:
            return cls.transfer_functions(table["num"], table["den"])
        raise ModelError(
            f"filter table takes lambda, or num and den; got {', '.join(sorted(map(str, keys)))}"
        )

    @classmethod
    def first_order(cls, lam, dof: int | None = None) -> ErrorFilter:
        """H(s) = 1/(s + lambda) per joint: r = e' + lambda e (lambda scalar or one per joint;
        ``dof`` may be left out for one lambda per joint)."""
        lam = np.array(lam, dtype=float).reshape(-1)
        if dof is None:
            if lam.size == 1:
                raise ModelError("filter: give dof for a single lambda, or one lambda per joint")
            dof = lam.size
        if lam.size == 1:
            lam = filled(dof, lam[0])
        if lam.shape != (dof,):
            raise ModelError(f"filter lambda must have 1 or {dof} entries, got {lam.size}")
        if not all_positive(lam):
            raise ModelError(
                f"filter lambda must be finite and positive (H(s) = 1/(s + lambda) stable), "
                f"got {lam.tolist()}"
            )
        return cls(lam, description=f"H(s) = 1/(s + lambda), lambda = {lam.tolist()}")

    @classmethod
    def transfer_functions(cls, num, den) -> ErrorFilter:
        """General diagonal H_i(s) = N_i(s)/D_i(s), coefficients highest power first.

        Requires deg D_i = deg N_i + 1 (strictly proper, relative degree one), equal leading
        coefficients (high-frequency gain s H_i(s) -> 1, so that r_i = e_i' + ...), and all poles
        and zeros in the open left half plane.
        """
        if len(num) != len(den) or len(num) == 0:
            raise ModelError("filter num and den must be lists with one polynomial per joint")
        cs, blocks = [], []
        for i, (nu, de) in enumerate(zip(num, den, strict=True)):
            N = _poly(f"num[{i}]", nu)
            D = _poly(f"den[{i}]", de)
            if D.size != N.size + 1:
                raise ModelError(
                    f"filter H_{i + 1}(s) must be strictly proper of relative degree 1 "
                    f"(deg den = deg num + 1), got deg num {N.size - 1}, deg den {D.size - 1}"
                )
            if not np.isclose(N[0], D[0], rtol=1e-9, atol=0.0):
                raise ModelError(
                    f"filter H_{i + 1}(s) must have high-frequency gain 1 (equal leading "
                    f"coefficients of num and den), got {N[0]} and {D[0]}"
                )
            for what, poly in (("poles", D), ("zeros", N)):
                roots = np.roots(poly)
                if roots.size and np.any(roots.real >= 0):
                    raise ModelError(
                        f"filter H_{i + 1}(s) {what} must be in the open left half plane, got "
                        f"{np.round(roots, 6).tolist()}"
                    )
            N = N / N[0]
            D = D / D[0]
            # D/N = s + c + rem/N
            quot, rem = np.polydiv(D, N)
            cs.append(quot[1])
            if N.size > 1 and np.any(np.abs(rem) > 1e-14):
                import scipy.signal  # only for a dynamic filter (its import is slow)

                a, b, cc, d = scipy.signal.tf2ss(rem, N)
                blocks.append((a, b[:, 0], cc[0, :]))
            else:
                blocks.append((np.zeros((0, 0)), np.zeros(0), np.zeros(0)))
        n = len(cs)
        m = sum(blk[0].shape[0] for blk in blocks)
        A_f = np.zeros((m, m))
        B_f = np.zeros((m, n))
        C_f = np.zeros((n, m))
        k = 0
        for i, (a, b, cc) in enumerate(blocks):
            o = a.shape[0]
            A_f[k : k + o, k : k + o] = a
            B_f[k : k + o, i] = b
            C_f[i, k : k + o] = cc
            k += o
        return cls(cs, A_f, B_f, C_f, description=f"H(s) = N(s)/D(s), num = {num}, den = {den}")

    def signals(self, q, qd, ref, x_f):
        """Eqs. (1)-(3) at one instant by the kernel
        :func:`adaptarm.control.kernels.filter_signals`.

        Parameters
        ----------
        q, qd : array_like, shape (n,)
        ref : Reference
            (q_d, q_d', q_d'').
        x_f : array_like, shape (m,)
            Filter state.

        Returns
        -------
        signals : ndarray, shape (5, n)
            Rows e, e', r, q_r', q_r''.
        dx_f : ndarray, shape (m,)
            x_f' = A_f x_f + B_f e.
        """
        from .kernels import filter_signals_jit

        asc = np.ascontiguousarray
        out = np.empty((5, self.dof))
        dx_f = np.empty(self.order)
        filter_signals_jit(
            asc(q, dtype=float),
            asc(qd, dtype=float),
            asc(ref[0], dtype=float),
            asc(ref[1], dtype=float),
            asc(ref[2], dtype=float),
            asc(x_f, dtype=float),
            self.c,
            self.A_f,
            self.B_f,
            self.C_f,
            *out,
            dx_f,
        )
        return out, dx_f

    def copy(self) -> ErrorFilter:
        """This filter with arrays of its own (c, A_f, B_f, C_f copied)."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.c = self.c.copy()
        out.A_f = self.A_f.copy()
        out.B_f = self.B_f.copy()
        out.C_f = self.C_f.copy()
        return out

    def __repr__(self) -> str:
        return f"<ErrorFilter {self.description}>"
