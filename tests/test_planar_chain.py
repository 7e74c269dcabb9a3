"""The n-link planar chain: its D, C, G against Pinocchio, its row-decoupled regressor against
its own D, C, G, Property 2, and the paper's arm as the case n = 2."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.models import PlanarChain, TwoLinkPlanar, get_model
from adaptarm.models.two_link import PAPER_PHYSICAL


def _pinocchio(chain: PlanarChain):
    """The same chain built in Pinocchio: revolute z joints, links along x, gravity along -y."""
    model = pin.Model()
    parent = 0
    for k in range(chain.dof):
        offset = np.array([chain.lengths[k - 1] if k else 0.0, 0.0, 0.0])
        jid = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(np.eye(3), offset), f"j{k}")
        inertia = pin.Inertia(
            chain.masses[k],
            np.array([chain.com[k], 0.0, 0.0]),
            np.diag([1e-3, 1e-3, chain.inertias[k]]),
        )
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        parent = jid
    model.gravity.linear = np.array([0.0, -chain.g, 0.0])
    return model, model.createData()


@pytest.mark.parametrize("n", [1, 3, 7])
def test_dynamics_match_pinocchio_and_regressor_is_row_decoupled(n):
    rng = np.random.default_rng(n)
    chain = PlanarChain(
        rng.uniform(0.2, 0.8, n),
        rng.uniform(0.5, 4.0, n),
        rng.uniform(0.05, 0.3, n),
        rng.uniform(0.001, 0.05, n),
        g=9.81,
    )
    model, data = _pinocchio(chain)
    for _ in range(5):
        q, qd, qr_d, qr_dd = rng.normal(size=(4, n))
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        G = pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(chain.mass_matrix(q), M, atol=1e-12)
        np.testing.assert_allclose(chain.coriolis_matrix(q, qd), C, atol=1e-12)
        np.testing.assert_allclose(chain.gravity(q), G, atol=1e-12)
        Psi = chain.regressor(q, qd, qr_d, qr_dd)
        # Eq. (5): Psi P = D qr'' + C(q, q') qr' + G, with Pinocchio's D, C, G
        np.testing.assert_allclose(Psi @ chain.parameters, M @ qr_dd + C @ qr_d + G, atol=1e-11)
        # Eq. (7): row i sees only its own block
        for i, blk in enumerate(chain.blocks):
            mask = np.ones(chain.n_parameters, bool)
            mask[blk] = False
            assert not Psi[i, mask].any()
        # Eq. (8): L Psi P = Psi M(L) P
        L = rng.uniform(0.3, 2.0, n)
        np.testing.assert_allclose(
            L * (Psi @ chain.parameters),
            Psi @ (chain.block_scaling(L) * chain.parameters),
            atol=1e-11,
        )
    assert chain.n_parameters == sum(3 * (n - i) - 1 for i in range(n))


def test_property_2_skew_symmetry():
    chain = PlanarChain.example(4)
    rng = np.random.default_rng(5)
    q, qd, w = rng.normal(size=(3, 4))
    eps = 1e-6
    Ddot = (chain.mass_matrix(q + eps * qd) - chain.mass_matrix(q - eps * qd)) / (2 * eps)
    N = Ddot - 2 * chain.coriolis_matrix(q, qd)
    np.testing.assert_allclose(N + N.T, 0.0, atol=1e-8)


def test_two_links_are_the_papers_arm():
    p = PAPER_PHYSICAL
    chain = PlanarChain(
        [p["l1"], p["l2"]], [p["m1"], p["m2"]], [p["lc1"], p["lc2"]], [p["I1"], p["I2"]], g=p["g"]
    )
    arm = TwoLinkPlanar.paper()
    rng = np.random.default_rng(6)
    for _ in range(5):
        q, qd = rng.normal(size=(2, 2))
        np.testing.assert_allclose(chain.mass_matrix(q), arm.mass_matrix(q), atol=1e-14)
        np.testing.assert_allclose(
            chain.coriolis_matrix(q, qd), arm.coriolis_matrix(q, qd), atol=1e-14
        )
        np.testing.assert_allclose(chain.gravity(q), arm.gravity(q), atol=1e-14)


def test_registered_and_validated():
    model = get_model("planar-3link")
    assert model.dof == 3 and model.n_parameters == 15
    from adaptarm.errors import ModelError

    with pytest.raises(ModelError, match="masses"):
        PlanarChain([1.0, 1.0], [1.0], [0.5, 0.5], [0.1, 0.1])
    with pytest.raises(ModelError, match="positive"):
        PlanarChain([1.0], [-1.0], [0.5], [0.1])
