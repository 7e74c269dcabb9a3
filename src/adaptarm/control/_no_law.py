"""The law slot of the controller's step template when it runs the built-in laws.

:mod:`adaptarm.control._step` imports its law slot from here on its line marked ``LAW``; for a
law of the :class:`adaptarm.control.Law` interface :func:`adaptarm.control.law.slot_module`
generates a module with the same names (``USER`` True, the law's regressor point and its
function, the batch's ``law_at`` for its constants), and the step is bound to it instead.
With ``USER`` False the compiler prunes the slot's branch: the built-in laws compile as before.
"""

from numba import njit

from adaptarm.control.kernels import law_at  # noqa: F401  (the slot's name for the batch)

USER = False
#: whether the slot's function allocates arrays (the built-in laws' kernels do not)
ALLOCATES = False


@njit(inline="always")
def user_point(q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, a):  # pragma: no cover
    return qd, qr_d, qr_dd


@njit(inline="always")
def user_rate(
    q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, Psi, z, P_hat, x_f, C, tau, dz, dP_hat, dx_f
):  # pragma: no cover - never called (USER is False)
    pass
