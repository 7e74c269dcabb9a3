r"""Compiled (Numba) rigid-body kernels of a URDF robot, packed from its Pinocchio model.

They compute what :class:`adaptarm.models.urdf.UrdfRobot` computes with Pinocchio -- D(q),
the Christoffel C(q, q'), G(q), the row-decoupled, base-reduced regressor Psi of Eqs. (5)-(7)
and D(q) with C q' + G in one pass for the plant -- as allocation-free ``numba.njit(cache=True)``
functions of plain arrays, so that a compiled loop can call them. Pinocchio stays the ground truth:
the tests compare every kernel with it (tests/test_urdf_kernels.py).

Structure
---------
:func:`kernel_arrays` packs, once per robot (cached), the kinematic tree of the Pinocchio model
(every joint has one velocity coordinate): parent indices, joint kinds (revolute, which covers
continuous joints, whose coordinate is the angle; or prismatic) and axes, joint placements
(rotation and translation in the parent joint frame), body inertias (mass, lever, rotational
inertia about the centre of mass, in the joint frame), gravity, the gather indices of Psi
(``UrdfRobot.columns``) and the work arrays of the recursions. The kernels take it as their
``arrays`` argument (a named tuple of arrays: one compiled signature serves every robot).
Measured alternative: one flat float64 buffer with named views is cheaper to pass from Python
(0.3 us to unbox against 5-10 us for the tuple) but 3-4 us slower per call inside a compiled
loop (building the views, and aliasing), so the tuple was kept: the compiled loop is the caller.

Algorithms (spatial vectors [linear; angular] at the world origin, Featherstone's notation)
-------------------------------------------------------------------------------------------
Forward kinematics gives each joint's world placement and its motion subspace S_i (6,),
[o_i x z_i; z_i] for a revolute joint through o_i about z_i, [z_i; 0] for a prismatic one, and
each body's spatial inertia I_k (6 x 6) in world coordinates. Then

- D(q): composite-rigid-body algorithm, D_ij = S_i^T Ic_j S_j for i an ancestor of j (or i = j),
  Ic_j the composite inertia of the subtree of j; zero between branches.
- C(q, q'): C = sum_k J_k^T (I_k Jdot_k + B_k J_k) with
  B_k = 1/2 [V_k x* I_k + (I_k V_k) xbar* - I_k V_k x], which is the Christoffel C (its
  C(q, u) w is the symmetric form whose diagonal is the Coriolis vector) and so equals
  Pinocchio's ``computeCoriolisMatrix``; with composites, C_ij = S_i^T (Ic_j Sdot_j + Bc_j S_j)
  and C_ji = S_j^T (Ic_j Sdot_i + Bc_j S_i) for i an ancestor of j, Sdot_i = V_i x S_i.
- G(q): S_i^T of the composite of I_k a_g, a_g = [-g; 0].
- Psi: the Slotine-Li regressor of the documentation's theory page ("Any URDF") in one
  recursion. The
  polarisation identity Y = Y_id(q, 0, q_r'') + 1/4 [Y_id(q, q' + q_r', 0) - Y_id(q, q' - q_r', 0)]
  is bilinear in the velocities, so with U_k, W_k the body velocities of q' and q_r' it reads,
  body by body, f_k = I_k A_k + 1/2 (U_k x* I_k W_k + W_k x* I_k U_k) with
  A_k = a_g + sum_i [S_i q_r''_i + 1/2 (U_i x S_i q_r'_i + W_i x S_i q'_i)] over the joints
  i supporting k; f_k is linear in body k's 10 inertial parameters (Pinocchio's order, rotational
  inertia at the joint frame), which gives a 6 x 10 block, and Y_ik = S_i^T of that block for
  each joint i supporting k. Row i of Psi then keeps the columns ``UrdfRobot.columns[i]`` as
  ``UrdfRobot.regressor`` does (the base-parameter map lives in P, not in Psi).
- D(q) and C q' + G for the plant (:func:`mass_and_bias`): the composite-rigid-body algorithm
  and the recursive Newton-Euler algorithm with q'' = 0 from one kinematics pass; the plant's
  q'' of Eq. (4) from them (friction, armature, the solve) is
  :func:`adaptarm.plants.dynamics.urdf_acceleration`, what
  :class:`adaptarm.plants.PinocchioPlant` computes with ABA.

The work arrays live in the packed structure: a kernel call is not thread-safe on one
``arrays``; :func:`kernel_arrays` with ``private=True`` gives a thread its own.
"""

from __future__ import annotations

import threading
import weakref
from typing import NamedTuple

import numba
import numpy as np

from ..errors import ModelError

REVOLUTE = 0
PRISMATIC = 1


class KernelArrays(NamedTuple):
    """The packed model of one URDF robot and the kernels' work arrays (module docstring)."""

    parent: np.ndarray  # (n,) int64: parent joint, -1 for the root
    kind: np.ndarray  # (n,) int64: REVOLUTE or PRISMATIC
    axis: np.ndarray  # (n, 3): joint axis in the joint frame
    place_R: np.ndarray  # (n, 3, 3): joint placement in the parent joint frame
    place_p: np.ndarray  # (n, 3)
    mass: np.ndarray  # (n,)
    lever: np.ndarray  # (n, 3): centre of mass in the joint frame
    inertia: np.ndarray  # (n, 3, 3): rotational inertia about the centre of mass
    gravity: np.ndarray  # (3,)
    psi_rows: np.ndarray  # (p,) int64: row of Psi of each entry of P
    psi_cols: np.ndarray  # (p,) int64: column of the full regressor Y it takes
    # work arrays
    R0: np.ndarray  # (n, 3, 3) world placements
    p0: np.ndarray  # (n, 3)
    S: np.ndarray  # (n, 6) motion subspaces in world coordinates
    Sd: np.ndarray  # (n, 6) their time derivatives V_i x S_i
    V: np.ndarray  # (n, 6) body velocities
    W: np.ndarray  # (n, 6) second body velocities (regressor)
    Acc: np.ndarray  # (n, 6) body accelerations
    I0: np.ndarray  # (n, 6, 6) world spatial inertias (composites after CRBA)
    B0: np.ndarray  # (n, 6, 6) Coriolis factors B_k (composites)
    F: np.ndarray  # (n, 6) body forces (composites)
    Y: np.ndarray  # (n, 10 n) full regressor
    blk: np.ndarray  # (3, 6, 10) regressor blocks of one body
    M: np.ndarray  # (n, n) mass matrix / Cholesky factor
    h: np.ndarray  # (n,) bias / right-hand side
    v6: np.ndarray  # (4, 6) small vectors
    m3: np.ndarray  # (2, 3, 3) small matrices
    v3: np.ndarray  # (3,) small vector
    u: np.ndarray  # (n,) effective torque (plant)


#: the leading fields of KernelArrays that say the robot (the rest are work arrays)
STRUCTURE = 11

_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # robot -> packed arrays
_cache_lock = threading.Lock()


def _pack(robot) -> KernelArrays:
    import pinocchio as pin

    model = robot.pin_model
    n = int(model.nv)
    if model.njoints - 1 != n:
        raise ModelError("URDF kernels need one velocity coordinate per joint")
    parent = np.empty(n, np.int64)
    kind = np.empty(n, np.int64)
    axis = np.empty((n, 3))
    place_R = np.empty((n, 3, 3))
    place_p = np.empty((n, 3))
    mass = np.empty(n)
    lever = np.empty((n, 3))
    inertia = np.empty((n, 3, 3))
    for j in range(1, model.njoints):
        k = j - 1
        jm = model.joints[j]
        if jm.idx_v != k:
            raise ModelError(f"joint {model.names[j]!r}: velocity index {jm.idx_v}, expected {k}")
        parent[k] = model.parents[j] - 1
        # the motion subspace S (Pinocchio's [linear; angular]) names the kind and the axis
        jd = jm.createData()
        jm.calc(jd, pin.neutral(model))
        S = np.asarray(jd.S).reshape(6)
        lin, ang = S[:3], S[3:]
        name = jm.shortname()
        if "Helical" in name or "JointModelH" in name:
            raise ModelError(f"joint {model.names[j]!r} ({name}) is not supported by the kernels")
        if np.linalg.norm(ang) > 0.5 and np.linalg.norm(lin) < 1e-12:
            kind[k], axis[k] = REVOLUTE, ang
        elif np.linalg.norm(lin) > 0.5 and np.linalg.norm(ang) < 1e-12:
            kind[k], axis[k] = PRISMATIC, lin
        else:
            raise ModelError(f"joint {model.names[j]!r} ({name}) is not supported by the kernels")
        placement = model.jointPlacements[j]
        place_R[k] = placement.rotation
        place_p[k] = placement.translation
        inert = model.inertias[j]
        mass[k] = inert.mass
        lever[k] = inert.lever
        inertia[k] = inert.inertia
    rows = np.concatenate([np.full(c.size, i, np.int64) for i, c in enumerate(robot.columns)])
    cols = np.concatenate([np.asarray(c, np.int64) for c in robot.columns])
    arrays = KernelArrays(
        parent,
        kind,
        axis,
        place_R,
        place_p,
        mass,
        lever,
        inertia,
        np.array(model.gravity.linear, dtype=float),
        rows,
        cols,
        np.zeros((n, 3, 3)),
        np.zeros((n, 3)),
        np.zeros((n, 6)),
        np.zeros((n, 6)),
        np.zeros((n, 6)),
        np.zeros((n, 6)),
        np.zeros((n, 6)),
        np.zeros((n, 6, 6)),
        np.zeros((n, 6, 6)),
        np.zeros((n, 6)),
        np.zeros((n, 10 * n)),
        np.zeros((3, 6, 10)),
        np.zeros((n, n)),
        np.zeros(n),
        np.zeros((4, 6)),
        np.zeros((2, 3, 3)),
        np.zeros(3),
        np.zeros(n),
    )
    for a in arrays[:STRUCTURE]:
        a.setflags(write=False)
    return arrays


def _fresh_work(arrays: KernelArrays) -> KernelArrays:
    work = KernelArrays._fields[STRUCTURE:]
    return arrays._replace(**{f: np.zeros_like(getattr(arrays, f)) for f in work})


def structure_key(arrays: KernelArrays) -> bytes:
    """What identifies the robot packed in ``arrays``: its kinematic tree, inertias and Psi
    layout as bytes (the work arrays left out); equal keys, equal kernels' results."""
    return b"".join(
        np.ascontiguousarray(a).tobytes() + str(np.shape(a)).encode() for a in arrays[:STRUCTURE]
    )


def kernel_arrays(robot, *, private: bool = False) -> KernelArrays:
    """The packed arrays of a URDF robot for the kernels of this module (module docstring).

    Parameters
    ----------
    robot : UrdfRobot
        The robot (its ``pin_model`` holds the true inertias, its ``columns`` the rows' blocks).
    private : bool, default False
        Return arrays with their own work buffers (for a second thread); otherwise the packed
        arrays are built once per robot and shared.

    Returns
    -------
    KernelArrays
    """
    base = getattr(robot, "base", robot)
    if not hasattr(base, "pin_model") or not hasattr(base, "columns"):
        raise ModelError(f"URDF kernels need a URDF robot, got {type(base).__name__}")
    with _cache_lock:
        arrays = _cache.get(base)
        if arrays is None:
            arrays = _cache[base] = _pack(base)
    return _fresh_work(arrays) if private else arrays


# ----------------------------------------------------------------------------- spatial algebra


@numba.njit(cache=True)
def _cross_motion(a, b, out):
    """out = a x b for motion vectors [v; w] (out distinct from a and b)."""
    out[0] = a[4] * b[2] - a[5] * b[1] + a[1] * b[5] - a[2] * b[4]
    out[1] = a[5] * b[0] - a[3] * b[2] + a[2] * b[3] - a[0] * b[5]
    out[2] = a[3] * b[1] - a[4] * b[0] + a[0] * b[4] - a[1] * b[3]
    out[3] = a[4] * b[5] - a[5] * b[4]
    out[4] = a[5] * b[3] - a[3] * b[5]
    out[5] = a[3] * b[4] - a[4] * b[3]


@numba.njit(cache=True)
def _cross_force(a, f, out, scale):
    """out += scale * (a x* f) for a motion a = [v; w] and a force f = [f; n]."""
    out[0] += scale * (a[4] * f[2] - a[5] * f[1])
    out[1] += scale * (a[5] * f[0] - a[3] * f[2])
    out[2] += scale * (a[3] * f[1] - a[4] * f[0])
    out[3] += scale * (a[4] * f[5] - a[5] * f[4] + a[1] * f[2] - a[2] * f[1])
    out[4] += scale * (a[5] * f[3] - a[3] * f[5] + a[2] * f[0] - a[0] * f[2])
    out[5] += scale * (a[3] * f[4] - a[4] * f[3] + a[0] * f[1] - a[1] * f[0])


@numba.njit(cache=True)
def _dot6(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


@numba.njit(cache=True)
def _mul66(Mx, x, out):
    for r in range(6):
        s = 0.0
        for c in range(6):
            s += Mx[r, c] * x[c]
        out[r] = s


@numba.njit(cache=True)
def _kinematics(q, arrays):
    """World placements, motion subspaces and spatial inertias (in I0) of every body."""
    parent, kind, axis = arrays.parent, arrays.kind, arrays.axis
    PR, Pp, R0, p0, S = arrays.place_R, arrays.place_p, arrays.R0, arrays.p0, arrays.S
    n = parent.shape[0]
    for k in range(n):
        ax, ay, az = axis[k, 0], axis[k, 1], axis[k, 2]
        # joint motion: rotation about / translation along the axis
        if kind[k] == REVOLUTE:
            c = np.cos(q[k])
            s = np.sin(q[k])
            t = 1.0 - c
            j00 = c + t * ax * ax
            j01 = t * ax * ay - s * az
            j02 = t * ax * az + s * ay
            j10 = t * ax * ay + s * az
            j11 = c + t * ay * ay
            j12 = t * ay * az - s * ax
            j20 = t * ax * az - s * ay
            j21 = t * ay * az + s * ax
            j22 = c + t * az * az
            jx = jy = jz = 0.0
        else:
            j00 = j11 = j22 = 1.0
            j01 = j02 = j10 = j12 = j20 = j21 = 0.0
            jx, jy, jz = ax * q[k], ay * q[k], az * q[k]
        # local = placement * joint motion
        lR = arrays.m3[0]
        lp = arrays.v3
        for r in range(3):
            a0, a1, a2 = PR[k, r, 0], PR[k, r, 1], PR[k, r, 2]
            lR[r, 0] = a0 * j00 + a1 * j10 + a2 * j20
            lR[r, 1] = a0 * j01 + a1 * j11 + a2 * j21
            lR[r, 2] = a0 * j02 + a1 * j12 + a2 * j22
            lp[r] = Pp[k, r] + a0 * jx + a1 * jy + a2 * jz
        i = parent[k]
        if i < 0:
            for r in range(3):
                p0[k, r] = lp[r]
                for cc in range(3):
                    R0[k, r, cc] = lR[r, cc]
        else:
            for r in range(3):
                p0[k, r] = (
                    p0[i, r] + R0[i, r, 0] * lp[0] + R0[i, r, 1] * lp[1] + R0[i, r, 2] * lp[2]
                )
                for cc in range(3):
                    R0[k, r, cc] = (
                        R0[i, r, 0] * lR[0, cc] + R0[i, r, 1] * lR[1, cc] + R0[i, r, 2] * lR[2, cc]
                    )
        zx = R0[k, 0, 0] * ax + R0[k, 0, 1] * ay + R0[k, 0, 2] * az
        zy = R0[k, 1, 0] * ax + R0[k, 1, 1] * ay + R0[k, 1, 2] * az
        zz = R0[k, 2, 0] * ax + R0[k, 2, 1] * ay + R0[k, 2, 2] * az
        if kind[k] == REVOLUTE:
            ox, oy, oz = p0[k, 0], p0[k, 1], p0[k, 2]
            S[k, 0] = oy * zz - oz * zy
            S[k, 1] = oz * zx - ox * zz
            S[k, 2] = ox * zy - oy * zx
            S[k, 3], S[k, 4], S[k, 5] = zx, zy, zz
        else:
            S[k, 0], S[k, 1], S[k, 2] = zx, zy, zz
            S[k, 3] = S[k, 4] = S[k, 5] = 0.0


@numba.njit(cache=True)
def _spatial_inertias(arrays):
    """I0[k]: body k's spatial inertia at the world origin, [[m, -[h]x], [[h]x, I_o]]."""
    R0, p0, I0, Ic = arrays.R0, arrays.p0, arrays.I0, arrays.inertia
    n = R0.shape[0]
    for k in range(n):
        m = arrays.mass[k]
        c = arrays.v3
        for r in range(3):
            c[r] = (
                p0[k, r]
                + R0[k, r, 0] * arrays.lever[k, 0]
                + R0[k, r, 1] * arrays.lever[k, 1]
                + R0[k, r, 2] * arrays.lever[k, 2]
            )
        # R Ic R^T + m (|c|^2 1 - c c^T)
        RI = arrays.m3[1]
        for r in range(3):
            for cc in range(3):
                RI[r, cc] = (
                    R0[k, r, 0] * Ic[k, 0, cc]
                    + R0[k, r, 1] * Ic[k, 1, cc]
                    + R0[k, r, 2] * Ic[k, 2, cc]
                )
        c2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        for r in range(3):
            for cc in range(3):
                v = RI[r, 0] * R0[k, cc, 0] + RI[r, 1] * R0[k, cc, 1] + RI[r, 2] * R0[k, cc, 2]
                v -= m * c[r] * c[cc]
                if r == cc:
                    v += m * c2
                I0[k, 3 + r, 3 + cc] = v
                I0[k, r, cc] = m if r == cc else 0.0
        hx, hy, hz = m * c[0], m * c[1], m * c[2]
        # top right -[h]x, bottom left [h]x
        I0[k, 0, 3], I0[k, 0, 4], I0[k, 0, 5] = 0.0, hz, -hy
        I0[k, 1, 3], I0[k, 1, 4], I0[k, 1, 5] = -hz, 0.0, hx
        I0[k, 2, 3], I0[k, 2, 4], I0[k, 2, 5] = hy, -hx, 0.0
        I0[k, 3, 0], I0[k, 3, 1], I0[k, 3, 2] = 0.0, -hz, hy
        I0[k, 4, 0], I0[k, 4, 1], I0[k, 4, 2] = hz, 0.0, -hx
        I0[k, 5, 0], I0[k, 5, 1], I0[k, 5, 2] = -hy, hx, 0.0


# --------------------------------------------------------------------------------- D, C, G


@numba.njit(cache=True)
def _mass_from_kinematics(arrays, out):
    parent, S, I0 = arrays.parent, arrays.S, arrays.I0
    n = parent.shape[0]
    for k in range(n - 1, -1, -1):  # composite inertias (parents have lower indices)
        i = parent[k]
        if i >= 0:
            for r in range(6):
                for c in range(6):
                    I0[i, r, c] += I0[k, r, c]
    f = arrays.v6[0]
    for k in range(n):
        _mul66(I0[k], S[k], f)
        j = k
        while j >= 0:
            v = _dot6(S[j], f)
            out[j, k] = v
            out[k, j] = v
            j = parent[j]


@numba.njit(cache=True)
def _zero_unrelated(parent, out):
    n = parent.shape[0]
    for k in range(n):
        for j in range(k):
            a = k
            while a > j:
                a = parent[a]
            if a != j:
                out[j, k] = 0.0
                out[k, j] = 0.0


@numba.njit(cache=True)
def mass_matrix(q, arrays, out):
    """D(q) into ``out`` (n, n): composite-rigid-body algorithm (Property 1: symmetric > 0)."""
    _kinematics(q, arrays)
    _spatial_inertias(arrays)
    _zero_unrelated(arrays.parent, out)
    _mass_from_kinematics(arrays, out)


@numba.njit(cache=True)
def _project_forces(parent, S, F, out):
    """Backward pass of the recursions: out_k = S_k^T F_k, each body's force F_k (world
    coordinates) added into its parent's, leaves first (bodies are numbered parents first)."""
    for k in range(S.shape[0] - 1, -1, -1):
        out[k] = _dot6(S[k], F[k])
        i = parent[k]
        if i >= 0:
            for r in range(6):
                F[i, r] += F[k, r]


@numba.njit(cache=True)
def gravity(q, arrays, out):
    """G(q) into ``out`` (n,)."""
    _kinematics(q, arrays)
    parent, S, F = arrays.parent, arrays.S, arrays.F
    n = parent.shape[0]
    g = arrays.gravity
    R0, p0 = arrays.R0, arrays.p0
    for k in range(n):
        m = arrays.mass[k]
        # F_k = I_k [-g; 0] = [-m g; h x (-g)], h = m c
        lx, ly, lz = arrays.lever[k, 0], arrays.lever[k, 1], arrays.lever[k, 2]
        cx = p0[k, 0] + R0[k, 0, 0] * lx + R0[k, 0, 1] * ly + R0[k, 0, 2] * lz
        cy = p0[k, 1] + R0[k, 1, 0] * lx + R0[k, 1, 1] * ly + R0[k, 1, 2] * lz
        cz = p0[k, 2] + R0[k, 2, 0] * lx + R0[k, 2, 1] * ly + R0[k, 2, 2] * lz
        gx, gy, gz = -m * g[0], -m * g[1], -m * g[2]
        F[k, 0], F[k, 1], F[k, 2] = gx, gy, gz
        F[k, 3] = cy * gz - cz * gy
        F[k, 4] = cz * gx - cx * gz
        F[k, 5] = cx * gy - cy * gx
    _project_forces(parent, S, F, out)


@numba.njit(cache=True)
def _velocities(qd, arrays, V):
    parent, S = arrays.parent, arrays.S
    n = parent.shape[0]
    for k in range(n):
        i = parent[k]
        for r in range(6):
            V[k, r] = (V[i, r] if i >= 0 else 0.0) + S[k, r] * qd[k]


@numba.njit(cache=True)
def coriolis_matrix(q, qd, arrays, out):
    """The Christoffel C(q, q') into ``out`` (n, n) (module docstring; Property 2)."""
    _kinematics(q, arrays)
    _spatial_inertias(arrays)
    parent, S, Sd, V, I0, B0 = arrays.parent, arrays.S, arrays.Sd, arrays.V, arrays.I0, arrays.B0
    n = parent.shape[0]
    _velocities(qd, arrays, V)
    iv = arrays.v6[0]
    for k in range(n):
        _cross_motion(V[k], S[k], Sd[k])
        # B_k = 1/2 [V x* I + (I V) xbar* - I V x]
        _mul66(I0[k], V[k], iv)
        Bk = B0[k]
        for c in range(6):
            # column c of V x* I: cross_force(V, I[:, c])
            col = arrays.v6[1]
            for r in range(6):
                col[r] = 0.0
            _cross_force(V[k], I0[k, :, c], col, 1.0)
            # column c of I (V x): I (V x e_c)
            e = arrays.v6[2]
            for r in range(6):
                e[r] = 0.0
            e[c] = 1.0
            vx = arrays.v6[3]
            _cross_motion(V[k], e, vx)
            for r in range(6):
                s = 0.0
                for t in range(6):
                    s += I0[k, r, t] * vx[t]
                col[r] -= s
            # column c of (I V) xbar*: e_c x* (I V)
            _cross_force(e, iv, col, 1.0)
            for r in range(6):
                Bk[r, c] = 0.5 * col[r]
    for k in range(n - 1, -1, -1):
        i = parent[k]
        if i >= 0:
            for r in range(6):
                for c in range(6):
                    I0[i, r, c] += I0[k, r, c]
                    B0[i, r, c] += B0[k, r, c]
    _zero_unrelated(parent, out)
    a = arrays.v6[0]
    b = arrays.v6[1]
    for k in range(n):
        # a = Ic_k Sdot_k + Bc_k S_k
        for r in range(6):
            s = 0.0
            for t in range(6):
                s += I0[k, r, t] * Sd[k, t] + B0[k, r, t] * S[k, t]
            a[r] = s
        out[k, k] = _dot6(S[k], a)
        j = parent[k]
        while j >= 0:
            out[j, k] = _dot6(S[j], a)
            # b = Ic_k Sdot_j + Bc_k S_j
            for r in range(6):
                s = 0.0
                for t in range(6):
                    s += I0[k, r, t] * Sd[j, t] + B0[k, r, t] * S[j, t]
                b[r] = s
            out[k, j] = _dot6(S[k], b)
            j = parent[j]


@numba.njit(cache=True)
def bias(q, qd, arrays, out):
    """C(q, q') q' + G(q) into ``out`` (n,): recursive Newton-Euler with q'' = 0."""
    _kinematics(q, arrays)
    _spatial_inertias(arrays)
    _bias_from_kinematics(qd, arrays, out)


@numba.njit(cache=True)
def _bias_from_kinematics(qd, arrays, out):
    parent, S, V, Acc, I0, F = arrays.parent, arrays.S, arrays.V, arrays.Acc, arrays.I0, arrays.F
    n = parent.shape[0]
    g = arrays.gravity
    _velocities(qd, arrays, V)
    sd = arrays.v6[0]
    iv = arrays.v6[1]
    for k in range(n):
        i = parent[k]
        _cross_motion(V[k], S[k], sd)
        for r in range(6):
            if i >= 0:
                base = Acc[i, r]
            else:
                base = -g[r] if r < 3 else 0.0
            Acc[k, r] = base + sd[r] * qd[k]
        _mul66(I0[k], Acc[k], F[k])
        _mul66(I0[k], V[k], iv)
        _cross_force(V[k], iv, F[k], 1.0)
    _project_forces(parent, S, F, out)


# ------------------------------------------------------------------------------- regressor


@numba.njit(cache=True)
def _inertia_block(R0, p0, k, x, B):
    """B (6, 10): I_k x as a linear map of body k's 10 parameters (joint frame), for x a
    motion vector in world coordinates; the block's rows are in body coordinates. (B is an
    array, not an index into a stack of blocks: a constant index would compile this once per
    value.)"""
    # to body coordinates: w_l = R^T w, v_l = R^T (v + w x p)
    wx, wy, wz = x[3], x[4], x[5]
    px, py, pz = p0[k, 0], p0[k, 1], p0[k, 2]
    ux = x[0] + wy * pz - wz * py
    uy = x[1] + wz * px - wx * pz
    uz = x[2] + wx * py - wy * px
    al0 = R0[k, 0, 0] * ux + R0[k, 1, 0] * uy + R0[k, 2, 0] * uz
    al1 = R0[k, 0, 1] * ux + R0[k, 1, 1] * uy + R0[k, 2, 1] * uz
    al2 = R0[k, 0, 2] * ux + R0[k, 1, 2] * uy + R0[k, 2, 2] * uz
    aw0 = R0[k, 0, 0] * wx + R0[k, 1, 0] * wy + R0[k, 2, 0] * wz
    aw1 = R0[k, 0, 1] * wx + R0[k, 1, 1] * wy + R0[k, 2, 1] * wz
    aw2 = R0[k, 0, 2] * wx + R0[k, 1, 2] * wy + R0[k, 2, 2] * wz
    for r in range(6):
        for c in range(10):
            B[r, c] = 0.0
    # linear: m a_l + a_w x h
    B[0, 0], B[1, 0], B[2, 0] = al0, al1, al2
    B[0, 2], B[0, 3] = -aw2, aw1
    B[1, 1], B[1, 3] = aw2, -aw0
    B[2, 1], B[2, 2] = -aw1, aw0
    # angular: h x a_l + I a_w  (-a_l x h)
    B[3, 2], B[3, 3] = al2, -al1
    B[4, 1], B[4, 3] = -al2, al0
    B[5, 1], B[5, 2] = al1, -al0
    # I a_w with [Ixx, Ixy, Iyy, Ixz, Iyz, Izz]
    B[3, 4], B[3, 5], B[3, 7] = aw0, aw1, aw2
    B[4, 5], B[4, 6], B[4, 8] = aw0, aw1, aw2
    B[5, 7], B[5, 8], B[5, 9] = aw0, aw1, aw2
    return al0, al1, al2, aw0, aw1, aw2


@numba.njit(cache=True)
def full_regressor(q, qd, qr_d, qr_dd, arrays, out):
    """The Slotine-Li regressor Y of all bodies' inertial parameters into ``out`` (n, 10 n):
    ``out @ inertial_parameters = D qr_dd + C(q, qd) qr_d + G`` (module docstring)."""
    _kinematics(q, arrays)
    parent, S, U, W, Acc = arrays.parent, arrays.S, arrays.V, arrays.W, arrays.Acc
    n = parent.shape[0]
    g = arrays.gravity
    R0, p0, blk = arrays.R0, arrays.p0, arrays.blk
    _velocities(qd, arrays, U)
    _velocities(qr_d, arrays, W)
    t1 = arrays.v6[0]
    t2 = arrays.v6[1]
    col = arrays.v6[2]
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[r, c] = 0.0
    for k in range(n):
        i = parent[k]
        _cross_motion(U[k], S[k], t1)
        _cross_motion(W[k], S[k], t2)
        for r in range(6):
            if i >= 0:
                base = Acc[i, r]
            else:
                base = -g[r] if r < 3 else 0.0
            Acc[k, r] = base + S[k, r] * qr_dd[k] + 0.5 * (t1[r] * qr_d[k] + t2[r] * qd[k])
        _inertia_block(R0, p0, k, Acc[k], blk[0])
        u0, u1, u2, u3, u4, u5 = _inertia_block(R0, p0, k, U[k], blk[1])
        w0, w1, w2, w3, w4, w5 = _inertia_block(R0, p0, k, W[k], blk[2])
        # body-coordinate U and W (returned by _inertia_block) for the cross products
        ub = arrays.v6[3]
        ub[0], ub[1], ub[2], ub[3], ub[4], ub[5] = u0, u1, u2, u3, u4, u5
        for c in range(10):
            # f = I a + 1/2 (U x* (I W) + W x* (I U)), in body coordinates
            for r in range(6):
                col[r] = blk[0, r, c]
                t1[r] = blk[2, r, c]  # I W column
                t2[r] = blk[1, r, c]  # I U column
            _cross_force(ub, t1, col, 0.5)
            ub[0], ub[1], ub[2], ub[3], ub[4], ub[5] = w0, w1, w2, w3, w4, w5
            _cross_force(ub, t2, col, 0.5)
            ub[0], ub[1], ub[2], ub[3], ub[4], ub[5] = u0, u1, u2, u3, u4, u5
            # to world coordinates: f0 = R f, n0 = R n + p x f0
            fx = R0[k, 0, 0] * col[0] + R0[k, 0, 1] * col[1] + R0[k, 0, 2] * col[2]
            fy = R0[k, 1, 0] * col[0] + R0[k, 1, 1] * col[1] + R0[k, 1, 2] * col[2]
            fz = R0[k, 2, 0] * col[0] + R0[k, 2, 1] * col[1] + R0[k, 2, 2] * col[2]
            px, py, pz = p0[k, 0], p0[k, 1], p0[k, 2]
            nx = (
                R0[k, 0, 0] * col[3]
                + R0[k, 0, 1] * col[4]
                + R0[k, 0, 2] * col[5]
                + py * fz
                - pz * fy
            )
            ny = (
                R0[k, 1, 0] * col[3]
                + R0[k, 1, 1] * col[4]
                + R0[k, 1, 2] * col[5]
                + pz * fx
                - px * fz
            )
            nz = (
                R0[k, 2, 0] * col[3]
                + R0[k, 2, 1] * col[4]
                + R0[k, 2, 2] * col[5]
                + px * fy
                - py * fx
            )
            j = k
            while j >= 0:
                out[j, 10 * k + c] = (
                    S[j, 0] * fx
                    + S[j, 1] * fy
                    + S[j, 2] * fz
                    + S[j, 3] * nx
                    + S[j, 4] * ny
                    + S[j, 5] * nz
                )
                j = parent[j]


@numba.njit(cache=True)
def regressor_entries(q, qd, qr_d, qr_dd, arrays, out):
    """The non-zero entries of Psi into ``out`` (p,): entry c sits in row ``arrays.psi_rows[c]``
    of Psi (each column of Psi has exactly one non-zero row, Eq. (7))."""
    full_regressor(q, qd, qr_d, qr_dd, arrays, arrays.Y)
    Y, rows, cols = arrays.Y, arrays.psi_rows, arrays.psi_cols
    for c in range(rows.shape[0]):
        out[c] = Y[rows[c], cols[c]]


@numba.njit(cache=True)
def regressor(q, qd, qr_d, qr_dd, arrays, out):
    """The row-decoupled, base-reduced Psi(q, q', q_r', q_r'') of Eqs. (5)-(7) into ``out``
    (n, p), as :meth:`adaptarm.models.urdf.UrdfRobot.regressor` builds it."""
    regressor_at(q, qd, qr_d, qr_dd, arrays, arrays.psi_rows[:0], out)


@numba.njit(cache=True)
def regressor_at(q, qd, qr_d, qr_dd, arrays, dest, out):
    """:func:`regressor` with its column c written to column ``dest[c]`` of ``out`` (every other
    entry zero; an empty ``dest``: column c itself), for a model that puts more columns
    between the robot's (friction)."""
    full_regressor(q, qd, qr_d, qr_dd, arrays, arrays.Y)
    Y, rows, cols = arrays.Y, arrays.psi_rows, arrays.psi_cols
    same = dest.shape[0] == 0
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[r, c] = 0.0
    for c in range(rows.shape[0]):
        out[rows[c], c if same else dest[c]] = Y[rows[c], cols[c]]


# ------------------------------------------------------------------- the plant's D and C q' + G


@numba.njit(cache=True)
def mass_and_bias(q, qd, arrays, D, h):
    """D(q) into ``D`` (n, n) and C(q, q') q' + G(q) into ``h`` (n,) from one kinematics pass:
    the recursive Newton-Euler algorithm with q'' = 0 (which leaves the body inertias in
    place), then the composite-rigid-body algorithm."""
    _kinematics(q, arrays)
    _spatial_inertias(arrays)
    _bias_from_kinematics(qd, arrays, h)
    _zero_unrelated(arrays.parent, D)
    _mass_from_kinematics(arrays, D)


__all__ = [
    "KernelArrays",
    "kernel_arrays",
    "mass_matrix",
    "coriolis_matrix",
    "gravity",
    "bias",
    "full_regressor",
    "regressor",
    "regressor_at",
    "regressor_entries",
    "mass_and_bias",
]
