"""A law adaptarm does not have built in: the paper's control with a normalized gradient.

    tau     = A_hat^-1 [Psi P_hat + K r + Ki z],   z' = r            (Eqs. 17, 18)
    P_hat'  = Gamma Psi^T r / (1 + nu ||Psi||_F^2)

with Psi = Psi(q, q', q_r', q_r'') the row-decoupled regressor and ||Psi||_F^2 the sum of the
squares of all its entries. The normalisation bounds the adaptation rate when the regressor is
large (fast motion, a heavy arm); nu = 0 is the paper's law (Eq. 23).

Name it from a scenario:

    [controller]
    law = "normalized.py:NormalizedGradient"    # relative to the scenario file
    K = [20.0, 20.0]
    gamma = 4.0
    nu = 0.3

This file imports only adaptarm's public interface.
"""

from adaptarm.control import Key, Law


class NormalizedGradient(Law):
    """The paper's control law (Eqs. 17, 18) with the normalized gradient update of P_hat."""

    name = "normalized"
    keys = {
        "K": Key.gain("n", doc="feedback gain K of Eq. (18)", unit="N m s/rad"),
        "Ki": Key.gain("n", 0.0, definite=False, doc="integral gain Ki of Eq. (18)",
                       unit="N m/rad"),
        "gamma": Key.gain("p", 1.0, doc="adaptation gain Gamma"),
        "nu": Key.number(1.0, nonneg=True, doc="normalisation weight nu"),
    }

    scratch = "p"  # W: Psi^T r

    @staticmethod
    def output_rate(Psi, r, z, P_hat, C, W, tau, dz, dP_hat):
        n, p = Psi.shape
        # ||Psi||_F^2, the sum of squares of every entry of Psi
        norm2 = 0.0
        for i in range(n):
            for j in range(p):
                norm2 += Psi[i, j] * Psi[i, j]
        # tau = A_hat^-1 [Psi P_hat + K r + Ki z] and z' = r
        for i in range(n):
            acc = 0.0
            for j in range(p):
                acc += Psi[i, j] * P_hat[j]
            for k in range(n):
                acc += C.K[i, k] * r[k] + C.Ki[i, k] * z[k]
            tau[i] = C.A_hat_inv[i] * acc
            dz[i] = r[i]
        # P_hat' = Gamma Psi^T r / (1 + nu ||Psi||_F^2), with Psi^T r in the scratch W
        for k in range(p):
            g = 0.0
            for i in range(n):
                g += Psi[i, k] * r[i]
            W[k] = g
        scale = 1.0 / (1.0 + C.nu * norm2)
        for j in range(p):
            acc = 0.0
            for k in range(p):
                acc += C.gamma[j, k] * W[k]
            dP_hat[j] = scale * acc
