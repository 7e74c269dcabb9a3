"""The paper's two-link arm: regressor identity, block structure, Properties 1 and 2."""

import numpy as np
import pytest

from adaptarm.errors import ModelError
from adaptarm.models import TwoLinkPlanar


@pytest.fixture
def arm():
    return TwoLinkPlanar.paper()


def _random_states(rng, n=2, k=50):
    for _ in range(k):
        yield (
            rng.uniform(-np.pi, np.pi, n),
            rng.normal(0, 2, n),
            rng.normal(0, 2, n),
            rng.normal(0, 5, n),
        )


def test_paper_parameters_realised_by_physical_arm(arm):
    np.testing.assert_allclose(
        arm.parameters, [1.66, 0.42, 0.63, 3.75, 1.25, 0.42, 0.63, 1.25], atol=1e-12
    )


def test_regressor_times_parameters_is_dynamics(arm):
    rng = np.random.default_rng(0)
    for q, qd, qr_d, qr_dd in _random_states(rng):
        lhs = arm.regressor(q, qd, qr_d, qr_dd) @ arm.parameters
        rhs = arm.mass_matrix(q) @ qr_dd + arm.coriolis_matrix(q, qd) @ qr_d + arm.gravity(q)
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12)


def test_regressor_is_row_decoupled(arm):
    rng = np.random.default_rng(1)
    for q, qd, qr_d, qr_dd in _random_states(rng, k=10):
        Psi = arm.regressor(q, qd, qr_d, qr_dd)
        for i, blk in enumerate(arm.blocks):
            mask = np.ones(arm.n_parameters, bool)
            mask[blk] = False
            assert np.all(Psi[i, mask] == 0.0)


def test_mass_matrix_symmetric_positive_definite(arm):
    for q2 in np.linspace(-np.pi, np.pi, 37):
        D = arm.mass_matrix(np.array([0.3, q2]))
        np.testing.assert_allclose(D, D.T, atol=1e-15)
        assert np.linalg.eigvalsh(D).min() > 0


def test_skew_symmetry_of_D_dot_minus_2C(arm):
    rng = np.random.default_rng(2)
    h = 1e-6
    for q, qd, _, _ in _random_states(rng, k=20):
        D_dot = (arm.mass_matrix(q + h * qd) - arm.mass_matrix(q - h * qd)) / (2 * h)
        S = D_dot - 2 * arm.coriolis_matrix(q, qd)
        np.testing.assert_allclose(S + S.T, 0.0, atol=1e-8)


def test_inconsistent_parameters_rejected():
    with pytest.raises(ModelError, match="P6 must equal P2"):
        TwoLinkPlanar([1.66, 0.42, 0.63, 3.75, 1.25, 0.5, 0.63, 1.25])
    with pytest.raises(ModelError, match="8 entries"):
        TwoLinkPlanar([1.0, 2.0])
