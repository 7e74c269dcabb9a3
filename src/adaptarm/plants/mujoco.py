"""MuJoCo as an independent plant: an MJCF built from the robot's kinematic tree and inertias.

No meshes and no geometry are needed: every body carries an explicit ``<inertial>`` and contact
is disabled. Each joint gets one ``<motor>`` whose ``gear`` is the true input scaling a_i, so the
paper's "uncertainty in the transmission" (Eq. 4, A tau) is literally MuJoCo's gear; the joint's
``damping``, ``frictionloss`` and ``armature`` are the viscous friction, Coulomb friction and
rotor inertia. Accelerations come from ``mujoco.mj_forward`` (``qacc``), which a continuous or
sampled closed loop integrates like any other plant.

Joint limits are not modelled (no ``range``), as in the paper and the Pinocchio plant, so the
only constraint MuJoCo ever solves is ``frictionloss``. A continuous (unbounded revolute) URDF
joint becomes a hinge marked ``limited="false"``: its ``qpos`` is the joint angle, which is
adaptarm's q for that joint directly (Pinocchio's (cos, sin) configuration is never needed).

MuJoCo's Coulomb friction (``frictionloss``) is a soft constraint solved by MuJoCo, not the tanh
law of the analytic and Pinocchio plants: the two agree only approximately, so exact comparisons
between plants use viscous friction and armature only.
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from ..errors import ModelError
from .base import Plant


@dataclass(frozen=True)
class BodySpec:
    """One body of a kinematic tree, with the joint that moves it relative to its parent.

    Attributes
    ----------
    name : str
    parent : int
        Index of the parent body in the list, or -1 for the world.
    pos : (3,) position of the body frame in the parent frame, m
    quat : (4,) orientation of the body frame in the parent frame (w, x, y, z)
    joint : "hinge" or "slide"
    axis : (3,) joint axis in the body frame
    mass : kg
    com : (3,) centre of mass in the body frame, m
    inertia : (3, 3) rotational inertia about the centre of mass, body axes, kg m^2
    continuous : bool
        A continuous (unbounded revolute) joint: an unlimited hinge whose angle is q.
    """

    name: str
    parent: int
    pos: tuple
    quat: tuple
    joint: str
    axis: tuple
    mass: float
    com: tuple
    inertia: tuple
    continuous: bool = False


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(x))


def tree_from_pinocchio(pin_model) -> tuple[list[BodySpec], np.ndarray]:
    """Bodies (one per 1-DoF joint, in Pinocchio's order, which is q's order) and gravity."""
    import pinocchio as pin

    from ..models.urdf import is_continuous

    q0 = pin.neutral(pin_model)
    bodies = []
    for j in range(1, pin_model.njoints):
        jm = pin_model.joints[j]
        jd = jm.createData()
        jm.calc(jd, q0)
        S = np.array(jd.S).reshape(6, -1)
        if S.shape[1] != 1:
            raise ModelError(f"mujoco plant: joint {pin_model.names[j]} is not a 1-DoF joint")
        lin, ang = S[:3, 0], S[3:, 0]
        if np.linalg.norm(ang) > 1e-12 and np.linalg.norm(lin) < 1e-12:
            kind, axis = "hinge", ang
        elif np.linalg.norm(ang) < 1e-12:
            kind, axis = "slide", lin
        else:
            raise ModelError(
                f"mujoco plant: joint {pin_model.names[j]} is neither revolute nor prismatic"
            )
        M = pin_model.jointPlacements[j]
        quat = pin.Quaternion(M.rotation)
        Y = pin_model.inertias[j]
        bodies.append(
            BodySpec(
                name=pin_model.names[j],
                parent=int(pin_model.parents[j]) - 1,
                pos=tuple(M.translation),
                quat=(quat.w, quat.x, quat.y, quat.z),
                joint=kind,
                axis=tuple(axis),
                mass=float(Y.mass),
                com=tuple(Y.lever),
                inertia=tuple(map(tuple, np.array(Y.inertia))),
                continuous=is_continuous(jm),
            )
        )
    return bodies, np.array(pin_model.gravity.linear, dtype=float)


def tree_from_two_link(physical: dict) -> tuple[list[BodySpec], np.ndarray]:
    """The paper's planar arm from its link data (``TwoLinkPlanar.physical``).

    Both joints turn about z; q = 0 is the arm stretched along x and gravity is (0, -g, 0) in
    the plane of motion, so that G(q) = [P4 c1 + P5 c12, P8 c12] (Eq. 25). The inertias about
    the other axes do not enter planar motion; they are set equal to the one about z.
    """
    eye = (1.0, 0.0, 0.0, 0.0)
    z = (0.0, 0.0, 1.0)
    I1, I2 = float(physical["I1"]), float(physical["I2"])
    I1 = max(I1, 1e-9)  # MuJoCo needs a positive inertia; I = 0 is a point mass
    I2 = max(I2, 1e-9)
    bodies = [
        BodySpec(
            "link1",
            -1,
            (0.0, 0.0, 0.0),
            eye,
            "hinge",
            z,
            float(physical["m1"]),
            (float(physical["lc1"]), 0.0, 0.0),
            tuple(map(tuple, np.eye(3) * I1)),
        ),
        BodySpec(
            "link2",
            0,
            (float(physical["l1"]), 0.0, 0.0),
            eye,
            "hinge",
            z,
            float(physical["m2"]),
            (float(physical["lc2"]), 0.0, 0.0),
            tuple(map(tuple, np.eye(3) * I2)),
        ),
    ]
    return bodies, np.array([0.0, -float(physical["g"]), 0.0])


def build_mjcf(
    bodies,
    gravity,
    *,
    gear,
    damping,
    frictionloss,
    armature,
    name="adaptarm",
    timestep: float = 1e-3,
    integrator: str = "Euler",
) -> str:
    """MJCF text of a tree of bodies with one motor per joint (gear a_i), no geometry.

    ``timestep`` and ``integrator`` (MuJoCo's ``Euler``, ``RK4``, ``implicit``, ...) matter only
    to code that steps the model with ``mj_step`` (the plant itself only asks for
    accelerations).
    """
    children: dict[int, list[int]] = {}
    for k, b in enumerate(bodies):
        children.setdefault(b.parent, []).append(k)
    lines = [
        f"<mujoco model={quoteattr(name)}>",
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option gravity="{_f(gravity)}" timestep="{timestep!r}" integrator="{integrator}">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <worldbody>",
    ]

    def emit(k: int, depth: int):
        b = bodies[k]
        pad = "  " * depth
        I = np.array(b.inertia, dtype=float)
        full = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
        lines.append(f'{pad}<body name={quoteattr(b.name)} pos="{_f(b.pos)}" quat="{_f(b.quat)}">')
        lines.append(
            f'{pad}  <inertial pos="{_f(b.com)}" mass="{b.mass!r}" fullinertia="{_f(full)}"/>'
        )
        unlimited = ' limited="false"' if b.continuous else ""
        lines.append(
            f'{pad}  <joint name={quoteattr(b.name)} type="{b.joint}" '
            f'axis="{_f(b.axis)}"{unlimited} '
            f'damping="{float(damping[k])!r}" frictionloss="{float(frictionloss[k])!r}" '
            f'armature="{float(armature[k])!r}"/>'
        )
        for c in children.get(k, []):
            emit(c, depth + 1)
        lines.append(f"{pad}</body>")

    for k in children.get(-1, []):
        emit(k, 2)
    lines += ["  </worldbody>", "  <actuator>"]
    for k, b in enumerate(bodies):
        lines.append(
            f"    <motor name={quoteattr('motor_' + b.name)} joint={quoteattr(b.name)} "
            f'gear="{float(gear[k])!r}" ctrllimited="false"/>'
        )
    lines += ["  </actuator>", "</mujoco>"]
    return "\n".join(lines)


class MujocoPlant(Plant):
    r"""q'' from MuJoCo for the robot's kinematic tree (module docstring).

    .. math:: (D + \mathrm{diag}\,I_a)\ddot q + C\dot q + G = A\tau - F_v\dot q
              + \tau_{\mathrm{frictionloss}}

    Parameters
    ----------
    robot : RobotModel
        A URDF robot (tree and inertias from its Pinocchio model) or a two-link arm with
        ``physical`` link data (:meth:`TwoLinkPlanar.paper`).
    input_scaling : array_like, shape (n,)
        True a_i, MuJoCo's motor gear.
    viscous, coulomb, armature : array_like, shape (n,), default 0
        MuJoCo joint ``damping``, ``frictionloss`` and ``armature``.
    payload : Payload, optional
        A rigid payload combined into the last body (``body_mass``, ``body_ipos``,
        ``body_inertia``, ``body_iquat`` of the MjModel) from ``payload.at`` on.

    Attributes
    ----------
    mj_model, mj_data : mujoco.MjModel, mujoco.MjData
    xml : str
        The generated MJCF.
    """

    def __init__(
        self, robot, input_scaling, *, viscous=0.0, coulomb=0.0, armature=0.0, payload=None
    ):
        from .._extras import require

        mujoco = require("mujoco", "mujoco", "plant engine 'mujoco'")

        base = getattr(robot, "base", robot)
        if hasattr(base, "pin_model"):
            bodies, gravity = tree_from_pinocchio(base.pin_model)
        elif getattr(base, "physical", None) is not None:
            bodies, gravity = tree_from_two_link(base.physical)
        else:
            raise ModelError(
                f"the mujoco plant needs a URDF robot or physical link data, got "
                f"{type(base).__name__} without them"
            )
        n = self._set_physics(robot, input_scaling, viscous, coulomb, armature)
        self.xml = build_mjcf(
            bodies,
            gravity,
            gear=self.input_scaling,
            damping=self.viscous,
            frictionloss=self.coulomb,
            armature=self.armature,
            name=base.name,
        )
        try:
            self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
        except ValueError as exc:
            msg = " ".join(str(exc).split())
            raise ModelError(
                f"mujoco plant: MuJoCo rejected the model built from {base.name}: {msg}"
            ) from None
        if self.mj_model.nv != n or self.mj_model.nu != n:
            raise ModelError(f"mujoco plant: expected {n} joints, MuJoCo built {self.mj_model.nv}")
        self.mj_data = mujoco.MjData(self.mj_model)
        self._mujoco = mujoco
        self.payload = payload
        if payload is not None:
            self._last_body = mujoco.mj_name2id(
                self.mj_model, mujoco.mjtObj.mjOBJ_BODY, bodies[-1].name
            )
            self._inertial = (self._body_inertial(), self._combined_inertial(payload))
            self._attached = [False]  # shared by this plant's pieces, as the MjModel is

    def _body_inertial(self) -> tuple:
        """(mass, ipos, inertia, iquat) of the last body as the MjModel holds them."""
        m, b = self.mj_model, self._last_body
        return (
            float(m.body_mass[b]),
            m.body_ipos[b].copy(),
            m.body_inertia[b].copy(),
            m.body_iquat[b].copy(),
        )

    def _combined_inertial(self, payload) -> tuple:
        """(mass, ipos, principal inertia, iquat) of the last body with the payload rigidly
        attached: masses add, the centre of mass is their weighted mean, and the inertias,
        each moved to it by the parallel-axis theorem, add; MuJoCo keeps the principal
        moments and the quaternion of the principal axes."""
        mujoco = self._mujoco
        m0, c0, d0, quat0 = self._body_inertial()
        R0_flat = np.empty(9)
        mujoco.mju_quat2Mat(R0_flat, quat0)
        R0 = R0_flat.reshape(3, 3)
        I0 = R0 @ np.diag(d0) @ R0.T
        mp, cp, Ip = payload.mass, np.array(payload.com), payload.inertia_matrix
        m = m0 + mp
        c = (m0 * c0 + mp * cp) / m

        def shift(mass, r):
            return mass * (float(r @ r) * np.eye(3) - np.outer(r, r))

        I = I0 + shift(m0, c0 - c) + Ip + shift(mp, cp - c)
        w, V = np.linalg.eigh(0.5 * (I + I.T))
        if np.linalg.det(V) < 0:
            V[:, 0] = -V[:, 0]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, V.reshape(-1))
        return m, c, np.maximum(w, 1e-12), quat

    def _set_payload(self, attached: bool) -> None:
        """Write the last body's inertial data with or without the payload (once per change)."""
        if attached == self._attached[0]:
            return
        m, b = self.mj_model, self._last_body
        mass, ipos, inertia, iquat = self._inertial[int(attached)]
        m.body_mass[b] = mass
        m.body_ipos[b] = ipos
        m.body_inertia[b] = inertia
        m.body_iquat[b] = iquat
        self._mujoco.mj_setConst(m, self.mj_data)
        self._attached[0] = attached

    def __reduce__(self):
        """Pickle as the constructor call (the engine's buffers are rebuilt), e.g. for Dask."""
        return (
            _rebuild,
            (
                MujocoPlant,
                self.model,
                self.input_scaling.copy(),
                dict(
                    viscous=self.viscous.copy(),
                    coulomb=self.coulomb.copy(),
                    armature=self.armature.copy(),
                    payload=self.payload,
                ),
            ),
        )

    #: MuJoCo resets its state (and warns) when a position, velocity or control exceeds this
    HUGE = 1e10

    def acceleration(self, t, q, qd, tau):
        """MuJoCo's qacc for (q, q', tau) (``mj_forward``).

        Non-finite or huge (> 1e10) inputs, which only an integrator's rejected trial step can
        produce, give NaN accelerations instead of MuJoCo's reset-and-warn, so that the step is
        rejected rather than continued from a reset state.
        """
        m, d = self.mj_model, self.mj_data
        for v in (q, qd, tau):
            if not np.all(np.abs(v) < self.HUGE):  # also catches NaN
                return np.full(self.dof, np.nan)
        if self.payload is not None:
            self._set_payload(self.payload_attached(t))
        d.qpos[:] = q
        d.qvel[:] = qd
        A = self.input_scaling_at(t)
        if A is not self.input_scaling:  # a plant whose A drifts: the gear follows it
            m.actuator_gear[:, 0] = A
        d.ctrl[:] = tau
        self._mujoco.mj_forward(m, d)
        return d.qacc.copy()

    def mass_matrix(self, q) -> np.ndarray:
        """MuJoCo's dense joint-space inertia (D + diag I_a) at q (``mj_fullM``)."""
        m, d = self.mj_model, self.mj_data
        d.qpos[:] = q
        self._mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        self._mujoco.mj_fullM(m, d, M)
        return M


def _rebuild(cls, model, input_scaling, kwargs):
    return cls(model, input_scaling, **kwargs)


__all__ = ["MujocoPlant", "BodySpec", "build_mjcf", "tree_from_pinocchio", "tree_from_two_link"]
