"""The robot-model interface shared by every model in adaptarm.

A model is what a robot *is*: its structure and its true parameters. It is immutable and holds no
per-run state, so one model can serve a plant and a controller at once.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class RobotModel(ABC):
    r"""Rigid serial robot in the row-decoupled form of the paper.

    The dynamics, Eq. (4), are

    .. math:: D(q)\ddot q + C(q, \dot q)\dot q + G(q) = A\tau,

    and the left side is linear in the parameters, row by row, Eqs. (5)-(7):

    .. math:: D\ddot q_r + C\dot q_r + G = \Psi(q, \dot q, \dot q_r, \ddot q_r) P,
              \quad \Psi = \mathrm{blockdiag}(\psi_1^T, \dots, \psi_n^T).

    Subclasses provide the attributes and methods below with exactly these names so that models
    stay interchangeable.

    Attributes
    ----------
    dof : int
        Number of joints n.
    parameters : ndarray, shape (p,)
        True row-decoupled parameter vector P = [p_1; ...; p_n] (a physical parameter shared by
        several rows appears once per row).
    blocks : tuple of slice
        ``blocks[i]`` is the slice of P (and of the columns of Psi) that belongs to row i.
    parameter_names : tuple of str
        One label per entry of P.
    """

    name: str = "robot"

    @property
    @abstractmethod
    def dof(self) -> int:
        """Number of joints n."""

    @property
    @abstractmethod
    def parameters(self) -> np.ndarray:
        """True row-decoupled parameter vector P, shape (p,)."""

    @property
    @abstractmethod
    def blocks(self) -> tuple[slice, ...]:
        """One slice of P per joint (row)."""

    @property
    def n_parameters(self) -> int:
        """Length p of P."""
        return int(self.parameters.shape[0])

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Labels of the entries of P (default ``p{row}_{k}``, 1-based)."""
        names = []
        for i, blk in enumerate(self.blocks):
            names += [f"p{i + 1}_{k + 1}" for k in range(blk.stop - blk.start)]
        return tuple(names)

    @abstractmethod
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix D(q), symmetric positive definite (Property 1), shape (n, n)."""

    @abstractmethod
    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Christoffel Coriolis matrix C(q, q'), with D' - 2C skew (Property 2), shape (n, n)."""

    @abstractmethod
    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity vector G(q), shape (n,)."""

    @abstractmethod
    def regressor(
        self, q: np.ndarray, qd: np.ndarray, qr_d: np.ndarray, qr_dd: np.ndarray
    ) -> np.ndarray:
        """Row-decoupled regressor Psi(q, q', q_r', q_r''), Eqs. (5)-(7), shape (n, p).

        ``regressor(q, qd, qr_d, qr_dd) @ parameters`` equals
        ``D(q) qr_dd + C(q, qd) qr_d + G(q)``; row i is zero outside ``blocks[i]``.
        """

    @property
    def shared_parameters(self) -> tuple[tuple[int, ...], ...]:
        """Groups of indices into P (0-based) that are copies of one physical parameter.

        The row decoupling of Eq. (7) duplicates a physical parameter once per row that sees it;
        each tuple lists those copies (in different blocks). Under persistent excitation the copy
        in row i converges to (ahat_i / a_i) times the truth (Eq. 24), so ratios of copies reveal
        ratios of actuator gains (:mod:`adaptarm.analysis.drift`). Default: none known.
        """
        return ()

    def regressor_into(self, q, qd, qr_d, qr_dd, out: np.ndarray) -> np.ndarray:
        """:meth:`regressor` written into a preallocated ``out`` (n, p); models may override
        this to avoid the allocation (the real-time controller calls it every step)."""
        out[...] = self.regressor(q, qd, qr_d, qr_dd)
        return out

    # ----------------------------------------------------------------- derived, shared helpers
    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q') q' + G(q): everything but the inertial term of Eq. (4)."""
        return self.coriolis_matrix(q, qd) @ qd + self.gravity(q)

    def block_scaling(self, scale: np.ndarray) -> np.ndarray:
        """Diagonal of M(L) of Eq. (10) for L = diag(scale): l_i repeated over block i, shape
        (p,)."""
        rows = self.__dict__.get("_block_rows")
        if rows is None:  # the row of each parameter, found once (the blocks never change)
            rows = np.empty(self.n_parameters, dtype=np.intp)
            for i, blk in enumerate(self.blocks):
                rows[blk] = i
            self.__dict__["_block_rows"] = rows
        return np.asarray(scale, dtype=float)[rows]

    def __repr__(self) -> str:
        return (
            f"<{type(self).__name__} {self.name!r}: dof={self.dof}, parameters={self.n_parameters}>"
        )


class StoredModel(RobotModel):
    """A :class:`RobotModel` whose structure is computed once at construction and stored:
    subclasses set ``_n`` (joints), ``_P`` (true P), ``_blocks`` (one slice per row) and
    ``_names`` (labels of P); this class serves them through the interface."""

    _n: int
    _P: np.ndarray
    _blocks: tuple[slice, ...]
    _names: tuple[str, ...]

    @property
    def dof(self) -> int:
        return self._n

    @property
    def parameters(self) -> np.ndarray:
        return self._P

    @property
    def blocks(self) -> tuple[slice, ...]:
        return self._blocks

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self._names
