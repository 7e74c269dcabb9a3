"""The plant and sensor kernels (adaptarm.plants.kernels, the friction kernels of
adaptarm.models.friction) against independent NumPy statements of the same equations, and the
sensor's noise stream: drawn up front for a whole run it equals what ``Sensor.measure`` draws."""

import math

import numpy as np
import pytest

from adaptarm.models import TwoLinkPlanar
from adaptarm.models.friction import WithFriction, coulomb_law
from adaptarm.plants import AnalyticPlant
from adaptarm.plants import kernels as K
from adaptarm.plants.faults import Disturbance, FaultyPlant, InputScalingChange, Sensor


# ------------------------------------------------------------------------------ actuator side
def _A_ref(t, A0, kind, at, to, duration):
    """A(t) of a step or ramp of the input scaling, stated directly."""
    if kind is None or t < at:
        return A0
    if kind == "step" or t >= at + duration:
        return to
    return A0 + (t - at) / duration * (to - A0)


@pytest.mark.parametrize("kind", [None, "step", "ramp"])
@pytest.mark.parametrize("dist", [None, "sine", "constant"])
@pytest.mark.parametrize("limit", [False, True])
def test_actuator_torque_is_A_sat_tau_plus_d(kind, dist, limit):
    rng = np.random.default_rng(11)
    n = 3
    A0 = rng.uniform(0.3, 1.5, n)
    to = rng.uniform(0.3, 1.5, n)
    lim = rng.uniform(1.0, 5.0, n) if limit else None
    amp = rng.normal(size=n)
    change = (
        None if kind is None else InputScalingChange(kind, 1.0, to, 2.0 if kind == "ramp" else None)
    )
    d = None if dist is None else Disturbance(dist, amp, 0.7 if dist == "sine" else None)
    plant = FaultyPlant(
        AnalyticPlant(_chain3(), A0), torque_limit=lim, disturbance=d, input_scaling_change=change
    )
    for t in rng.uniform(0.0, 4.0, 40):
        tau = rng.normal(0.0, 6.0, n)
        A = _A_ref(t, A0, kind, 1.0, to, 2.0)
        sat = tau if lim is None else np.clip(tau, -lim, lim)
        dref = (
            np.zeros(n)
            if dist is None
            else (amp * math.sin(2 * math.pi * 0.7 * t) if dist == "sine" else amp)
        )
        np.testing.assert_array_equal(plant.input_scaling_at(t), A)
        np.testing.assert_array_equal(plant.saturate(tau), sat)
        np.testing.assert_allclose(
            plant.joint_torque(t, tau), A * sat + dref, rtol=1e-15, atol=1e-15
        )


def _chain3():
    from adaptarm.models import get_model

    return get_model("planar-3link")


def test_step_piece_reads_A_at_the_interval_midpoint():
    # RK4's last stage of the interval that ends at the step sees the value before it
    arm = TwoLinkPlanar.paper()
    plant = FaultyPlant(
        AnalyticPlant(arm, [0.6, 0.6]),
        input_scaling_change=InputScalingChange("step", 1.0, [0.3, 0.9]),
    )
    before, after = plant.piece(0.999, 1.0), plant.piece(1.0, 1.001)
    np.testing.assert_array_equal(before.input_scaling_at(1.0), [0.6, 0.6])
    np.testing.assert_array_equal(after.input_scaling_at(1.0), [0.3, 0.9])
    np.testing.assert_array_equal(plant.input_scaling_at(1.0), [0.3, 0.9])
    q, qd, tau = np.array([0.2, 0.5]), np.array([0.1, -0.3]), np.array([2.0, 1.0])
    u = np.array([0.6, 0.6]) * tau
    np.testing.assert_allclose(
        before.acceleration(1.0, q, qd, tau),
        np.linalg.solve(arm.mass_matrix(q), u - arm.bias(q, qd)),
        rtol=1e-14,
    )


def test_analytic_plant_arrays_hold_the_rigid_model_and_its_friction():
    arm = TwoLinkPlanar.paper()
    fm = WithFriction(arm, viscous=[0.3, 0.2], coulomb=[0.2, 0.1], armature=[0.05, 0.02])
    plant = AnalyticPlant(fm, [0.6, 0.7])
    a = plant.arrays(arm)  # a loop with the rigid arm's kernels: friction from the arrays
    assert plant.kernel_model is arm and plant.kernel_support() is None
    np.testing.assert_array_equal(a.P, arm.parameters)
    np.testing.assert_array_equal(a.fric_P, fm.parameters)
    assert a.friction and a.a_kind == K.A_CONSTANT and a.torque_limit.size == 0
    assert not plant.arrays(fm).friction  # the friction model's own kernels carry it
    np.testing.assert_array_equal(plant.arrays(fm).P, fm.parameters)
    faulty = FaultyPlant(plant, torque_limit=[3.0, 3.0])
    assert faulty.kernel_support() is None and faulty.arrays().torque_limit.tolist() == [3.0, 3.0]
    assert not AnalyticPlant(arm, [0.6, 0.7]).arrays().friction


# ------------------------------------------------------------------------------------ friction
def test_friction_model_is_the_tanh_law_and_the_diagonal_armature():
    rng = np.random.default_rng(2)
    arm = TwoLinkPlanar.paper()
    Fv, Fc, Ia, eps = rng.uniform(0, 1, 2), rng.uniform(0, 1, 2), rng.uniform(0, 1, 2), 0.05
    fm = WithFriction(arm, viscous=Fv, coulomb=Fc, armature=Ia, coulomb_smoothing=eps)
    for _ in range(50):
        q, qd = rng.normal(size=2), rng.normal(0, 0.2, 2)
        np.testing.assert_allclose(
            fm.friction(qd), Fv * qd + Fc * np.tanh(qd / eps), rtol=1e-15, atol=1e-17
        )
        np.testing.assert_array_equal(fm.mass_matrix(q), arm.mass_matrix(q) + np.diag(Ia))
    np.testing.assert_allclose(coulomb_law(np.array([-1.0, 1.0]), 1e-3), [-1.0, 1.0])


# -------------------------------------------------------------------------------------- sensor
class _OldSensor:
    """The NumPy sensor as it was written before the kernel (noise drawn per sample)."""

    def __init__(self, dof, period, position_noise, velocity_noise, seed, resolution, velocity, d):
        self.n, self.h, self.sq, self.sv = dof, period, position_noise, velocity_noise
        self.res, self.velocity, self.d = resolution, velocity, d
        self.rng = np.random.default_rng(seed)
        self.buf = np.zeros((d + 1, 2, dof))
        self.k, self.q_prev = 0, None

    def measure(self, q, qd):
        n = self.n
        q_m = np.array(q, dtype=float)
        if self.sq:
            q_m += self.rng.normal(0.0, self.sq, n)
        if self.res is not None:
            q_m = self.res * np.round(q_m / self.res)
        if self.velocity == "measured":
            qd_m = np.array(qd, dtype=float)
            if self.sv:
                qd_m += self.rng.normal(0.0, self.sv, n)
        else:
            qd_m = np.zeros(n) if self.q_prev is None else (q_m - self.q_prev) / self.h
            self.q_prev = q_m
        d = self.d
        if d == 0:
            self.k += 1
            return q_m, qd_m
        slot = self.k % (d + 1)
        self.buf[slot, 0], self.buf[slot, 1] = q_m, qd_m
        src = 0 if self.k < d else (self.k - d) % (d + 1)
        self.k += 1
        return self.buf[src, 0].copy(), self.buf[src, 1].copy()


SENSORS = [
    dict(position_noise=1e-4, velocity_noise=1e-3),
    dict(position_noise=1e-4),
    dict(velocity_noise=1e-3, delay_samples=2),
    dict(encoder_counts=4096, velocity="differentiated"),
    dict(position_noise=1e-3, encoder_counts=65536, velocity="differentiated", delay_samples=3),
    dict(position_noise=2e-4, velocity_noise=1e-3, encoder_counts=1000, delay_samples=1),
    dict(),
]


@pytest.mark.parametrize("opts", SENSORS)
def test_sensor_kernel_equals_the_numpy_sensor_bit_for_bit(opts):
    # 2,600 samples: the chunked noise draws (1,024 samples at a time) cross two chunk edges
    n, h, seed = 2, 1e-3, 17
    new = Sensor(n, h, seed=seed, **opts)
    res = None if "encoder_counts" not in opts else 2 * math.pi / opts["encoder_counts"]
    old = _OldSensor(
        n,
        h,
        opts.get("position_noise", 0.0),
        opts.get("velocity_noise", 0.0),
        seed,
        res,
        opts.get("velocity", "measured"),
        opts.get("delay_samples", 0),
    )
    rng = np.random.default_rng(5)
    N = 2600
    Q, QD = rng.uniform(-3, 3, (N, n)), rng.normal(size=(N, n))
    got = np.array([np.concatenate(new.measure(Q[k], QD[k])) for k in range(N)])
    want = np.array([np.concatenate(old.measure(Q[k], QD[k])) for k in range(N)])
    np.testing.assert_array_equal(got, want)
    # the compiled loop's way: the whole run's noise drawn up front, the same kernel
    a = new.arrays(N - 1)
    qm, qdm = np.empty(n), np.empty(n)
    whole = np.empty((N, 2 * n))
    for k in range(N):
        K.sensor_measure(
            Q[k],
            QD[k],
            k,
            a.Zq,
            a.Zqd,
            k,
            a.position_noise,
            a.velocity_noise,
            a.resolution,
            a.differentiated,
            a.period,
            a.buf,
            a.q_prev,
            qm,
            qdm,
        )
        whole[k, :n], whole[k, n:] = qm, qdm
    np.testing.assert_array_equal(whole, want)


def test_normal_draws_equal_scaled_standard_normals():
    # the identity the up-front draw rests on: rng.normal(0, s, n) == s * rng.standard_normal(n)
    for seed in range(5):
        r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
        a = np.concatenate(
            [np.concatenate((r1.normal(0, 1e-4, 3), r1.normal(0, 2e-3, 3))) for _ in range(500)]
        )
        Zq, Zqd = K.draw_noise(r2, 500, 3, True, True)
        b = np.concatenate([np.concatenate((1e-4 * Zq[k], 2e-3 * Zqd[k])) for k in range(500)])
        np.testing.assert_array_equal(a, b)


def test_sensor_reset_repeats_the_noise():
    s = Sensor(2, 1e-3, position_noise=1e-3, velocity_noise=1e-2, seed=4)
    z = np.zeros(2)
    first = [s.measure(z, z) for _ in range(1500)]
    s.reset()
    again = [s.measure(z, z) for _ in range(1500)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    assert np.std(np.array(first)[:, 0]) > 5e-4


# ------------------------------------------------------------------- Eq. (4): the plant's q''
def _oracle(rigid, q, qd, u, Ia, Fv, Fc, eps):
    """q'' of Eq. (4) stated plainly in NumPy from the rigid model's D, C, G."""
    D = rigid.mass_matrix(q) + np.diag(Ia)
    friction = Fv * qd + Fc * np.tanh(qd / eps)
    rhs = u - rigid.coriolis_matrix(q, qd) @ qd - rigid.gravity(q) - friction
    return np.linalg.solve(D, rhs)


def _loop_acceleration(plant, kernel_model):
    """q'' as the compiled loop's plant computes it (its ``plant_derivative``, bound to the
    kernels of ``kernel_model``, on the plant's arrays for them)."""
    from adaptarm.models.kernels import kernels_for, pack_geometry
    from adaptarm.simulation.compiled.engine import loop_module

    ks = kernels_for(kernel_model)
    loop = loop_module(ks)
    geom = loop.workspace(pack_geometry(ks.geometry(kernel_model)))
    pa = plant.arrays(kernel_model)
    n = plant.dof

    def qdd(q, qd, u):
        W, M, out = np.empty((3, n)), np.empty((3, n, n)), np.full(n, np.nan)
        assert loop.plant_derivative(
            q,
            qd,
            u,
            geom,
            pa.P,
            pa.friction,
            pa.fric_P,
            pa.fric_cols,
            pa.coulomb_smoothing,
            M[0],
            M[1],
            W[0],
            M[2],
            W[1],
            W[2],
            out,
        )
        return out

    return qdd


def _friction(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.1, 0.8, n), rng.uniform(0.1, 1.0, n), rng.uniform(0.01, 0.2, n), 0.05


@pytest.mark.parametrize(
    "case", ["two-link", pytest.param("planar-3link-friction", marks=pytest.mark.slow)]
)
def test_plant_acceleration_is_eq4_in_numpy(case):
    """The compiled loop's plant (rigid kernels with the plant's friction arrays, and a
    friction model's own kernels) and the analytic plant against
    np.linalg.solve(D + diag I_a, u - C q' - G - F_v q' - F_c tanh(q'/eps))."""
    rigid = TwoLinkPlanar.paper() if case == "two-link" else _chain3()
    n = rigid.dof
    if case == "two-link":
        Fv = Fc = Ia = np.zeros(n)
        eps = 1.0
        model = rigid
    else:
        Fv, Fc, Ia, eps = _friction(n, 5)
        model = WithFriction(rigid, viscous=Fv, coulomb=Fc, armature=Ia, coulomb_smoothing=eps)
    plant = AnalyticPlant(model, np.full(n, 0.8))
    engines = {
        "loop": _loop_acceleration(plant, rigid),
        "analytic": lambda q, qd, u: plant.acceleration_of_joint_torque(0.0, q, qd, u),
    }
    if model is not rigid:
        engines["loop, friction kernels"] = _loop_acceleration(plant, model)
    rng = np.random.default_rng(9)
    for _ in range(20):
        q, qd, u = rng.normal(0, 1.5, n), rng.normal(0, 0.3, n), rng.normal(0, 8.0, n)
        ref = _oracle(rigid, q, qd, u, Ia, Fv, Fc, eps)
        for name, f in engines.items():
            np.testing.assert_allclose(
                f(q, qd, u), ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max(), err_msg=name
            )


def test_urdf_plant_acceleration_is_pinocchio_aba():
    """The compiled loop's plant of a URDF robot with friction and armature, and the URDF plant
    kernel, against Pinocchio's ABA (armature in the model, friction taken off u) and the
    NumPy statement of Eq. (4) from the robot's D, C, G."""
    pin = pytest.importorskip("pinocchio")
    from adaptarm.models import get_model
    from adaptarm.models.urdf_kernels import kernel_arrays
    from adaptarm.plants.dynamics import urdf_acceleration_jit
    from adaptarm.plants.pinocchio import PinocchioPlant

    robot = get_model("panda")
    n = robot.dof
    Fv, Fc, Ia, eps = _friction(n, 6)
    plant = PinocchioPlant(
        robot, np.ones(n), viscous=Fv, coulomb=Fc, armature=Ia, coulomb_smoothing=eps
    )
    m = pin.Model(robot.pin_model)
    m.armature = Ia
    d = m.createData()
    loop = _loop_acceleration(plant, robot)
    pa, arrays = plant.arrays(robot), kernel_arrays(robot, private=True)
    out = np.empty(n)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, qd, u = rng.normal(0, 1.0, n), rng.normal(0, 0.5, n), rng.normal(0, 5.0, n)
        ref = pin.aba(m, d, robot.coordinates(q), qd, u - Fv * qd - Fc * np.tanh(qd / eps))
        np.testing.assert_allclose(
            _oracle(robot, q, qd, u, Ia, Fv, Fc, eps),
            ref,
            rtol=1e-10,
            atol=1e-10 * np.abs(ref).max(),
        )
        assert urdf_acceleration_jit(q, qd, u, True, pa.fric_P, pa.fric_cols, eps, arrays, out)
        for got in (loop(q, qd, u), out):
            np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max())


def test_analytic_plant_refuses_a_mass_matrix_that_is_not_positive_definite():
    """The analytic plant solves Eq. (4) as the compiled loop does: an indefinite D(q) is an
    error (which the loops report as a diverged run), not a number; a non-finite D (a
    diverged state) gives a non-finite q''."""

    class Indefinite(TwoLinkPlanar):
        def mass_matrix(self, q):
            return np.diag([1.0, -0.5])

    arm = TwoLinkPlanar.paper()
    bad = AnalyticPlant(Indefinite(arm.parameters), [1.0, 1.0])
    q, qd, tau = np.array([0.2, 0.4]), np.zeros(2), np.array([1.0, 2.0])
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        bad.acceleration(0.0, q, qd, tau)
    assert not np.isfinite(
        AnalyticPlant(arm, [1.0, 1.0]).acceleration(0.0, np.array([np.nan, 0.0]), qd, tau)
    ).any()
