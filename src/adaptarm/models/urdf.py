r"""Any serial robot from a URDF, with the exact row-decoupled Slotine-Li regressor (Pinocchio).

The regressor
-------------
Pinocchio's inverse-dynamics regressor Y_id(q, v, a) (``computeJointTorqueRegressor``) satisfies
Y_id(q, v, a) pi = M(q) a + C(q, v) v + g(q) for the stacked inertial parameters pi of the bodies
(10 per body: m, m c, and the rotational inertia at the joint frame). It is *not* the
Slotine-Li regressor, which needs C(q, q') q_r' with two different velocities. Because the
Christoffel C(q, u) w is the symmetric bilinear form whose diagonal is the Coriolis vector,
the polarisation identity gives it exactly from three calls (NOTES.md, "A general robot"):

.. math:: Y(q, \dot q, \dot q_r, \ddot q_r) = Y_{id}(q, 0, \ddot q_r)
          + \tfrac14\left[Y_{id}(q, \dot q + \dot q_r, 0) - Y_{id}(q, \dot q - \dot q_r, 0)\right]

(gravity cancels in the bracket and is kept once in the first term), so that
:math:`Y\pi = D\ddot q_r + C(q, \dot q)\dot q_r + G`, the left side of Eq. (5).

Row decoupling, Eqs. (5)-(7)
----------------------------
Row i of Y only involves the bodies that joint i supports, and among their columns only some are
ever non-zero. Row i keeps exactly the columns it can see (``base_parameters=False``), or, by
default, that row's *base parameters*: a rank-revealing QR with column pivoting
(:func:`scipy.linalg.qr`) of row i stacked over random states (fixed seed, so the result is
reproducible) picks independent columns Y_b and expresses the others as Y_d = Y_b beta; the
block of P for row i is then p_i = pi_b + beta pi_d, and psi_i^T = Y_b. Every physical parameter
that several rows see is duplicated, one copy per row, exactly as in the paper's two-link arm.
"""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
import threading

import numpy as np
import scipy.linalg

from ..errors import ModelError
from .base import StoredModel

#: Pinocchio's order of a body's 10 inertial parameters (``Inertia.toDynamicParameters``).
DYNAMIC_PARAMETER_NAMES = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")

#: Seed of the random states used to find each row's base parameters.
BASE_PARAMETER_SEED = 20240601

#: Relative threshold on |R_kk| / |R_00| of the pivoted QR below which a column is dependent.
RANK_TOLERANCE = 1e-9


@contextlib.contextmanager
def _captured_stderr():
    """Capture what C++ code writes to file descriptor 2 (urdfdom prints parse errors there)."""
    captured = {"text": ""}
    try:
        fd = 2
        saved = os.dup(fd)
    except OSError:  # no real stderr (embedded interpreter): nothing to capture
        yield captured
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield captured
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            captured["text"] = tmp.read().decode("utf-8", "replace")


def _first_error_line(text: str) -> str:
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("Error:"):
            return line[len("Error:"):].strip()
    return ""


def _load_pinocchio_model(path: str):
    """``pinocchio.buildModelFromUrdf`` with one-line errors (no meshes, no geometry)."""
    import pinocchio as pin

    if not os.path.exists(path):
        raise ModelError(f"URDF file not found: {path}")
    if os.path.isdir(path):
        raise ModelError(f"URDF path is a directory, not a file: {path}")
    if not os.access(path, os.R_OK):
        raise ModelError(f"URDF file cannot be read (permission denied): {path}")
    with _captured_stderr() as err:
        try:
            model = pin.buildModelFromUrdf(path)
        except (ValueError, RuntimeError) as exc:
            model = None
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if model is None:
        detail = _first_error_line(err["text"])
        raise ModelError(
            f"URDF file {path} is not a valid URDF model"
            + (f" ({detail})" if detail else f" ({msg})")
        )
    _check_inertial_numbers(path)
    return model


def _check_inertial_numbers(path: str) -> None:
    """Every number of every ``<inertial>`` must be finite as written: the URDF parser reads
    "nan" or "inf" as 0 or keeps it, so the model's own check would report a wrong value."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):  # the URDF parser accepted it: nothing more to say here
        return
    for link in root.iter("link"):
        for inertial in link.findall("inertial"):
            for tag, attrs in (("mass", ("value",)), ("origin", ("xyz", "rpy")),
                               ("inertia", ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))):
                for el in inertial.findall(tag):
                    for attr in attrs:
                        text = el.get(attr)
                        if text is None:
                            continue
                        try:
                            ok = all(np.isfinite(float(x)) for x in text.split())
                        except ValueError:
                            ok = False
                        if not ok:
                            what = tag if tag == "mass" else f"{tag} {attr}"
                            raise ModelError(
                                f"URDF {path}: link {link.get('name')!r} has {what} "
                                f"{text.strip()!r}; it must be a finite number"
                            )


def _lock_joints(model, locked_joints, path: str):
    """Reduce ``model`` with the named joints locked at their neutral position."""
    import pinocchio as pin

    if isinstance(locked_joints, str):
        locked_joints = (locked_joints,)
    names = list(model.names)[1:]
    ids = []
    for k, name in enumerate(locked_joints):
        if name in list(locked_joints)[:k]:
            raise ModelError(f"locked joint {name!r} is listed twice")
        if not isinstance(name, str) or name not in names:
            raise ModelError(
                f"locked joint {name!r} is not a joint of {path} (joints: {', '.join(names)})"
            )
        ids.append(model.getJointId(name))
    if not ids:
        return model
    return pin.buildReducedModel(model, ids, pin.neutral(model))


def _check_inertias(model, path: str) -> None:
    """Each body's mass must be positive and its rotational inertia positive semidefinite and
    physically consistent (triangle inequality of the principal moments)."""
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        body = model.names[j]
        if not np.isfinite(inertia.mass) or inertia.mass <= 0:
            raise ModelError(f"URDF {path}: the body moved by joint {body!r} has mass {inertia.mass}; it must be positive")
        eig = np.linalg.eigvalsh(np.asarray(inertia.inertia))
        tol = 1e-12 * max(1.0, float(np.abs(eig).max()))
        if not np.all(np.isfinite(eig)) or eig.min() < -tol or 2 * eig.max() > eig.sum() + tol:
            raise ModelError(
                f"URDF {path}: the body moved by joint {body!r} has a physically impossible "
                f"inertia (principal moments {np.round(eig, 9).tolist()})"
            )


def _check_structure(model, path: str, locked) -> None:
    if model.nv == 0:
        extra = " left after locking joints" if locked else ""
        raise ModelError(f"URDF {path} has no movable joints{extra}")
    bad = [
        f"{model.names[j]} ({model.joints[j].shortname()})"
        for j in range(1, model.njoints)
        if model.nqs[j] != 1 or model.nvs[j] != 1
    ]
    if bad:
        raise ModelError(
            f"URDF {path}: only 1-DoF revolute or prismatic joints are supported, got "
            f"{', '.join(bad)} (lock them with locked_joints)"
        )


class UrdfRobot(StoredModel):
    r"""A fixed-base serial (or tree) robot loaded from a URDF, backed by Pinocchio.

    Build with :func:`from_urdf`. D, C and G come from Pinocchio's ``crba`` (symmetrised),
    ``computeCoriolisMatrix`` (Christoffel, so D' - 2C is skew, Property 2) and
    ``computeGeneralizedGravity``; the regressor is the row-decoupled Psi of Eqs. (5)-(7) built
    from the polarisation identity (module docstring).

    Attributes
    ----------
    pin_model : pinocchio.Model
        The (reduced) Pinocchio model holding the true inertias. Treat as read-only.
    joint_names : tuple of str
        Names of the n movable joints, in the order of q.
    source : str
        Absolute path of the URDF.
    locked_joints : tuple of str
    base_parameters : bool
        Whether each row's block holds that row's base parameters (True) or every column the
        row sees (False).
    inertial_parameters : ndarray, shape (10 * n_bodies,)
        Pinocchio's stacked dynamic parameters pi (not row-decoupled).
    columns : tuple of ndarray
        ``columns[i]``: the columns of the full regressor Y that row i keeps.

    Notes
    -----
    ``parameter_names`` read ``"<row joint>|<body joint>.<parameter>"``; a trailing ``+``
    marks a base parameter that absorbs other columns (p_i = pi_b + beta pi_d).
    """

    def __init__(self, pin_model, *, source: str, locked_joints=(), base_parameters=True,
                 name: str | None = None, description: str = ""):
        _check_structure(pin_model, source, locked_joints)
        _check_inertias(pin_model, source)
        self.pin_model = pin_model
        self._local = threading.local()  # one pinocchio.Data per thread (shared, cached model)
        self.source = source
        self.locked_joints = tuple(locked_joints)
        self.base_parameters = bool(base_parameters)
        self.name = name if name is not None else pin_model.name or os.path.basename(source)
        self.description = description
        self._n = int(pin_model.nv)
        self.joint_names = tuple(pin_model.names[j] for j in range(1, pin_model.njoints))
        pi = np.concatenate(
            [pin_model.inertias[j].toDynamicParameters() for j in range(1, pin_model.njoints)]
        )
        pi.setflags(write=False)
        self.inertial_parameters = pi
        self._build_blocks()

    @property
    def _data(self):
        """This thread's Pinocchio work buffers (the model is shared by every run and thread)."""
        try:
            return self._local.data
        except AttributeError:
            self._local.data = self.pin_model.createData()
            return self._local.data

    # ------------------------------------------------------------------ construction helpers
    def _random_state(self, rng):
        n = self._n
        return (rng.uniform(-np.pi, np.pi, n), rng.normal(0.0, 2.0, n), rng.normal(0.0, 2.0, n),
                rng.normal(0.0, 5.0, n))

    def _build_blocks(self) -> None:
        model, n = self.pin_model, self._n
        n_cols = 10 * (model.njoints - 1)
        rng = np.random.default_rng(BASE_PARAMETER_SEED)
        n_samples = max(60, 3 * n_cols)
        W = np.empty((n, n_samples, n_cols))
        for k in range(n_samples):
            W[:, k, :] = self.full_regressor(*self._random_state(rng))
        pi = self.inertial_parameters
        columns, blocks, P, names = [], [], [], []
        start = 0
        for i in range(n):
            joint = i + 1  # 1-DoF joints only: row i belongs to Pinocchio joint i + 1
            seen = np.concatenate(
                [np.arange(10 * (j - 1), 10 * j) for j in sorted(model.subtrees[joint])]
            )
            Wi = W[i][:, seen]
            norms = np.linalg.norm(Wi, axis=0)
            keep = norms > RANK_TOLERANCE * norms.max()
            seen, Wi = seen[keep], Wi[:, keep]
            if self.base_parameters:
                _, R, piv = scipy.linalg.qr(Wi, mode="economic", pivoting=True)
                diag = np.abs(np.diag(R))
                rank = int(np.sum(diag > RANK_TOLERANCE * diag[0]))
                beta = scipy.linalg.solve_triangular(R[:rank, :rank], R[:rank, rank:])
                order = np.argsort(piv[:rank])
                base = piv[:rank][order]
                beta = beta[order]
                p_i = pi[seen[base]] + beta @ pi[seen[piv[rank:]]]
                combined = np.any(np.abs(beta) > 1e-12, axis=1)
                cols_i = seen[base]
            else:
                p_i = pi[seen]
                cols_i = seen
                combined = np.zeros(seen.size, bool)
            columns.append(cols_i)
            blocks.append(slice(start, start + cols_i.size))
            start += cols_i.size
            P.append(p_i)
            for c, comb in zip(cols_i, combined):
                body = self.joint_names[c // 10]
                label = f"{self.joint_names[i]}|{body}.{DYNAMIC_PARAMETER_NAMES[c % 10]}"
                names.append(label + ("+" if comb else ""))
        self.columns = tuple(columns)
        self._blocks = tuple(blocks)
        P = np.concatenate(P)
        P.setflags(write=False)
        self._P = P
        self._names = tuple(names)
        self._rows = np.concatenate([np.full(c.size, i) for i, c in enumerate(columns)])
        self._cols = np.concatenate(columns)
        self._psi_cols = np.arange(P.size)

    # -------------------------------------------------------------------------- interface

    @property
    def shared_parameters(self) -> tuple[tuple[int, ...], ...]:
        """Copies of one physical inertial parameter in several rows (for the drift monitor).

        A column that is a single body parameter (no ``+``: not combined with others by the
        base-parameter reduction) and appears in several rows' blocks is the same physical
        parameter duplicated by the row decoupling of Eq. (7); those indices form a group.
        Groups are kept only where the true values agree, as they must.
        """
        if not hasattr(self, "_shared"):
            groups: dict[str, list[int]] = {}
            for j, name in enumerate(self._names):
                if not name.endswith("+"):
                    groups.setdefault(name.split("|", 1)[1], []).append(j)
            P = self._P
            shared = []
            for idx in groups.values():
                if len(idx) > 1 and np.allclose(P[idx], P[idx[0]], rtol=1e-9, atol=0.0) \
                        and abs(P[idx[0]]) > 1e-12:
                    shared.append(tuple(idx))
            self._shared = tuple(shared)
        return self._shared

    def mass_matrix(self, q):
        import pinocchio as pin

        M = pin.crba(self.pin_model, self._data, np.asarray(q, float))
        return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle only

    def coriolis_matrix(self, q, qd):
        import pinocchio as pin

        return pin.computeCoriolisMatrix(
            self.pin_model, self._data, np.asarray(q, float), np.asarray(qd, float)
        ).copy()

    def gravity(self, q):
        import pinocchio as pin

        return pin.computeGeneralizedGravity(self.pin_model, self._data, np.asarray(q, float)).copy()

    def bias(self, q, qd):
        import pinocchio as pin

        return pin.nonLinearEffects(
            self.pin_model, self._data, np.asarray(q, float), np.asarray(qd, float)
        ).copy()

    def full_regressor(self, q, qd, qr_d, qr_dd) -> np.ndarray:
        """Slotine-Li regressor Y of all bodies' inertial parameters, shape (n, 10 n_bodies).

        ``full_regressor(q, qd, qr_d, qr_dd) @ inertial_parameters`` equals
        D(q) qr_dd + C(q, qd) qr_d + G(q) (polarisation identity, module docstring).
        """
        import pinocchio as pin

        m, d = self.pin_model, self._data
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        qr_d = np.asarray(qr_d, float)
        zero = np.zeros(self._n)
        Y = pin.computeJointTorqueRegressor(m, d, q, zero, np.asarray(qr_dd, float)).copy()
        Yp = pin.computeJointTorqueRegressor(m, d, q, qd + qr_d, zero).copy()
        Ym = pin.computeJointTorqueRegressor(m, d, q, qd - qr_d, zero)
        Y += 0.25 * (Yp - Ym)
        return Y

    def regressor(self, q, qd, qr_d, qr_dd):
        Y = self.full_regressor(q, qd, qr_d, qr_dd)
        Psi = np.zeros((self._n, self._P.size))
        Psi[self._rows, self._psi_cols] = Y[self._rows, self._cols]
        return Psi

    def __reduce__(self):
        return (_rebuild, (self.source, self.locked_joints, self.base_parameters, self.name,
                           self.description))


def _rebuild(source, locked_joints, base_parameters, name, description):
    robot = from_urdf(source, locked_joints=locked_joints, base_parameters=base_parameters)
    if robot.name == name and robot.description == description:
        return robot
    return _named(robot, name, description)


@functools.lru_cache(maxsize=64)
def _named(robot: UrdfRobot, name: str, description: str) -> UrdfRobot:
    return UrdfRobot(robot.pin_model, source=robot.source, locked_joints=robot.locked_joints,
                     base_parameters=robot.base_parameters, name=name, description=description)


@functools.lru_cache(maxsize=64)
def _cached(path: str, stamp: tuple, locked: tuple, base_parameters: bool) -> UrdfRobot:
    model = _lock_joints(_load_pinocchio_model(path), locked, path)
    return UrdfRobot(model, source=path, locked_joints=locked, base_parameters=base_parameters)


def from_urdf(path, *, locked_joints=(), base_parameters: bool = True) -> UrdfRobot:
    """Robot model of a URDF file: D, C, G and the row-decoupled regressor of Eqs. (5)-(7).

    Parameters
    ----------
    path : str or os.PathLike
        URDF file. Only kinematics and inertials are read: mesh files are not needed.
    locked_joints : sequence of str, optional
        Joints to lock at their neutral position (e.g. a gripper's fingers); their links are
        merged into the parent body (``pinocchio.buildReducedModel``).
    base_parameters : bool, default True
        Reduce each row's block to that row's identifiable combinations (module docstring);
        with False the block holds every inertial parameter the row sees.

    Returns
    -------
    UrdfRobot
        Cached per (file, modification time, locked joints, base_parameters): loading the same
        robot again is free.

    Raises
    ------
    ModelError
        If the file is missing or not a valid URDF, names a locked joint it does not have,
        has no movable joints, or has joints other than 1-DoF revolute/prismatic ones.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ModelError(f"URDF path must be a string, got {type(path).__name__}")
    path = os.path.abspath(os.fspath(path))
    try:
        st = os.stat(path)
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None
    if stamp is None:
        _load_pinocchio_model(path)  # raises the right one-line error
    if isinstance(locked_joints, str):
        locked_joints = (locked_joints,)
    try:
        locked = tuple(locked_joints)
    except TypeError:
        raise ModelError("locked_joints must be a list of joint names") from None
    return _cached(path, stamp, locked, bool(base_parameters))


__all__ = ["UrdfRobot", "from_urdf", "DYNAMIC_PARAMETER_NAMES"]
