r"""Any serial robot from a URDF, with the exact row-decoupled Slotine-Li regressor (Pinocchio).

The regressor
-------------
Pinocchio's inverse-dynamics regressor Y_id(q, v, a) (``computeJointTorqueRegressor``) satisfies
Y_id(q, v, a) pi = M(q) a + C(q, v) v + g(q) for the stacked inertial parameters pi of the bodies
(10 per body: m, m c, and the rotational inertia at the joint frame). It is *not* the
Slotine-Li regressor, which needs C(q, q') q_r' with two different velocities. Because the
Christoffel C(q, u) w is the symmetric bilinear form whose diagonal is the Coriolis vector,
the polarisation identity gives it exactly from three calls (the documentation's theory page,
"Any URDF"):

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

Continuous joints
-----------------
A URDF ``continuous`` joint (an unbounded revolute joint) is Pinocchio's JointModelRUBX/Y/Z or
JointModelRevoluteUnboundedUnaligned, configured by (cos theta, sin theta): nq = 2, nv = 1.
adaptarm keeps its angle theta as the joint's single coordinate of q (unbounded: q = theta and
q = theta + 2 pi are the same pose), so q, q', q'' all have one entry per joint. Every call into
Pinocchio goes through :class:`JointCoordinates`, which maps q to Pinocchio's configuration
vector; velocities and accelerations need no conversion.
"""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
import threading
import warnings
from collections.abc import Mapping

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
            return line[len("Error:") :].strip()
    return ""


#: largest URDF file read, bytes (meshes are separate files and never read)
URDF_LIMIT = 64 * 2**20

#: joint types that move (the ones with an axis and, but for continuous, limits)
_MOVING = ("revolute", "continuous", "prismatic")


def _load_pinocchio_model(path: str, locked: tuple = (), balance_inertia: bool = False):
    """``pinocchio.buildModelFromXML`` of the file's text, with one-line errors (no meshes, no
    geometry), and its ``<mimic>`` joints (follower -> leader). The file is read once, by
    :func:`adaptarm.io.read_input` (a regular file of at most ``URDF_LIMIT`` bytes), and its
    joints and inertials are checked as written."""
    import xml.etree.ElementTree as ET

    from .._extras import require
    from ..io import read_input

    pin = require("pinocchio", "urdf", f"URDF robot {path}")

    data = read_input(path, what="URDF file", limit=URDF_LIMIT, error=ModelError)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    model = _build(pin, text, path)
    try:
        root = ET.fromstring(text)
    except ET.ParseError:  # the URDF parser accepted it: nothing more to say here
        return model, {}
    _check_inertial_numbers(root, path)
    mimics = _check_joints(root, path, {k[0] if isinstance(k, tuple) else k for k in locked})
    if balance_inertia and _balance_inertias(root, path):
        model = _build(pin, ET.tostring(root, encoding="unicode"), path)
    return model, mimics


def _build(pin, text: str, path: str):
    with _captured_stderr() as err:
        try:
            model = pin.buildModelFromXML(text)
        except (ValueError, RuntimeError) as exc:
            model = None
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if model is None:
        detail = _first_error_line(err["text"])
        raise ModelError(
            f"URDF file {path} is not a valid URDF model"
            + (f" ({detail})" if detail else f" ({msg})")
        )
    return model


def _numbers(text: str | None) -> list[float] | None:
    """The numbers of an attribute (None if it is absent or not numbers)."""
    if text is None:
        return None
    try:
        return [float(x) for x in text.split()]
    except ValueError:
        return None


def _check_inertial_numbers(root, path: str) -> None:
    """Every number of every ``<inertial>`` must be finite as written: the URDF parser reads
    "nan" or "inf" as 0 or keeps it, so the model's own check would report a wrong value."""
    for link in root.iter("link"):
        for inertial in link.findall("inertial"):
            for tag, attrs in (
                ("mass", ("value",)),
                ("origin", ("xyz", "rpy")),
                ("inertia", ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")),
            ):
                for el in inertial.findall(tag):
                    for attr in attrs:
                        text = el.get(attr)
                        if text is None:
                            continue
                        values = _numbers(text)
                        if values is None or not all(np.isfinite(values)):
                            what = tag if tag == "mass" else f"{tag} {attr}"
                            raise ModelError(
                                f"URDF {path}: link {link.get('name')!r} has {what} "
                                f"{text.strip()!r}; it must be a finite number"
                            )


def _check_joints(root, path: str, locked: set) -> dict:
    """Each moving joint that is not locked must have a non-zero finite axis and limits with
    lower <= upper (a revolute or prismatic joint): the URDF parser would leave a joint that
    moves nothing, or drop inverted limits and with them the ``q_bounds`` guard. Returns the
    ``<mimic>`` joints, follower -> leader (:func:`_check_mimic`)."""
    mimics = {}
    for joint in root.iter("joint"):
        name = joint.get("name")
        if joint.get("type") not in _MOVING or name in locked:
            continue
        for axis in joint.findall("axis"):
            xyz = _numbers(axis.get("xyz", "1 0 0"))
            if xyz is None or len(xyz) != 3 or not all(np.isfinite(xyz)) or not any(xyz):
                raise ModelError(
                    f"URDF {path}: joint {name!r} has axis xyz={axis.get('xyz')!r}; it must "
                    "be three finite numbers, not all zero"
                )
        for limit in joint.findall("limit") if joint.get("type") != "continuous" else ():
            lo, hi = (_numbers(limit.get(k, "0")) for k in ("lower", "upper"))
            if (
                lo is None
                or hi is None
                or len(lo) != 1
                or len(hi) != 1
                or np.isnan(lo[0])
                or np.isnan(hi[0])
            ):
                raise ModelError(
                    f"URDF {path}: joint {name!r} has limit lower={limit.get('lower')!r} "
                    f"upper={limit.get('upper')!r}; they must be numbers"
                )
            if lo[0] > hi[0]:
                raise ModelError(
                    f"URDF {path}: joint {name!r} has limit lower={lo[0]:g} > "
                    f"upper={hi[0]:g}; give lower <= upper"
                )
        for mimic in joint.findall("mimic"):
            mimics[name] = mimic.get("joint")
    return mimics


def _check_mimic(model, mimics: dict, path: str) -> None:
    """A ``<mimic>`` joint left movable after locking is refused: the URDF parser would make
    it an independent actuated joint, which the real robot's is not."""
    for j in range(1, model.njoints):
        name = model.names[j]
        if name in mimics:
            raise ModelError(
                f"URDF {path}: joint {name!r} mimics joint {mimics[name]!r}; mimic joints are "
                "not supported: lock it with locked_joints, or remove the <mimic> (to study the "
                "dynamics with it as an independent joint: from_urdf(..., mimic='independent'))"
            )


#: the six entries of a URDF ``<inertia>``, and where each sits in the matrix
_INERTIA_ENTRIES = (
    ("ixx", 0, 0),
    ("iyy", 1, 1),
    ("izz", 2, 2),
    ("ixy", 0, 1),
    ("ixz", 0, 2),
    ("iyz", 1, 2),
)


def _inertia_tolerance(eig: np.ndarray) -> float:
    """Rounding allowed in the checks of principal moments ``eig``, kg m^2."""
    return 1e-12 * max(1.0, float(np.abs(eig).max()))


def _violates_triangle(eig: np.ndarray) -> bool:
    """Whether principal moments ``eig`` break the triangle inequality (each pair's sum at
    least the third) beyond rounding."""
    return bool(2 * eig.max() > eig.sum() + _inertia_tolerance(eig))


def _balance_inertias(root, path: str) -> bool:
    r"""Move every link inertia that breaks the triangle inequality to the nearest valid one.

    With principal moments :math:`I_1 \le I_2 \le I_3` and :math:`I_1 + I_2 < I_3`, the nearest
    inertia (Frobenius norm) with :math:`I_1 + I_2 \ge I_3` has the same principal axes and
    moments :math:`I_1 + d, I_2 + d, I_3 - d`, :math:`d = (I_3 - I_1 - I_2) / 3`; it is written
    back in the frame of the ``<inertial>``. Each change is reported in a warning naming the
    link. An inertia that is not positive semidefinite is left as it is (it stays an error).

    Returns
    -------
    bool
        Whether any inertia was changed (``root`` is edited in place).
    """
    changed = False
    for link in root.iter("link"):
        for el in link.findall("inertial/inertia"):
            inertia = np.zeros((3, 3))
            for attr, r, c in _INERTIA_ENTRIES:
                inertia[r, c] = inertia[c, r] = float(el.get(attr, "0"))
            eig, axes = np.linalg.eigh(inertia)
            if eig.min() < -_inertia_tolerance(eig) or not _violates_triangle(eig):
                continue
            d = (eig[2] - eig[0] - eig[1]) / 3.0
            new = eig + d * np.array([1.0, 1.0, -1.0])
            balanced = (axes * new) @ axes.T
            for attr, r, c in _INERTIA_ENTRIES:
                el.set(attr, repr(float(balanced[r, c])))
            warnings.warn(
                f"URDF {path}: link {link.get('name')!r}: inertia balanced to satisfy the "
                f"triangle inequality, principal moments {np.round(eig, 9).tolist()} -> "
                f"{np.round(new, 9).tolist()} kg m^2 (each moved by {d:.3g})",
                stacklevel=2,
            )
            changed = True
    return changed


def is_continuous(joint_model) -> bool:
    """Whether a Pinocchio joint is a continuous (unbounded revolute) joint: nq = 2, nv = 1."""
    kind = joint_model.shortname()
    return (
        joint_model.nq == 2
        and joint_model.nv == 1
        and ("RUB" in kind or "RevoluteUnbounded" in kind)
    )


class JointCoordinates:
    r"""The map from adaptarm's q (one coordinate per joint) to Pinocchio's configuration vector.

    A 1-DoF revolute or prismatic joint's coordinate is copied; a continuous joint's angle
    theta becomes (cos theta, sin theta) at the joint's ``idx_q`` (module docstring). Built from
    the joints' ``idx_q``, ``idx_v`` and ``nq``; when a model has no continuous joint, q *is*
    the configuration and the map is the identity.

    Parameters
    ----------
    pin_model : pinocchio.Model
        A model whose joints are all 1-DoF (nv = 1).
    """

    def __init__(self, pin_model):
        self.nq = int(pin_model.nq)
        self.nv = int(pin_model.nv)
        plain_q, plain_v, angle_q, angle_v = [], [], [], []
        for j in range(1, pin_model.njoints):
            jm = pin_model.joints[j]
            if is_continuous(jm):
                angle_q.append(jm.idx_q)
                angle_v.append(jm.idx_v)
            else:
                plain_q.append(jm.idx_q)
                plain_v.append(jm.idx_v)
        self._plain_q = np.array(plain_q, dtype=np.intp)
        self._plain_v = np.array(plain_v, dtype=np.intp)
        self._cos_q = np.array(angle_q, dtype=np.intp)
        self._sin_q = self._cos_q + 1
        self._angle_v = np.array(angle_v, dtype=np.intp)
        # configuration entry k is built from q[_source[k]] (a continuous angle fills two)
        source = np.empty(self.nq, dtype=np.intp)
        source[self._plain_q] = self._plain_v
        source[self._cos_q] = self._angle_v
        source[self._sin_q] = self._angle_v
        self._source = source
        #: whether q is Pinocchio's configuration as it is (no continuous joint)
        self.identity = not angle_q and self.nq == self.nv
        #: positions in q of the continuous joints' angles
        self.continuous = self._angle_v.copy()
        self.continuous.setflags(write=False)

    def __call__(self, q) -> np.ndarray:
        """Pinocchio's configuration vector, shape (nq,), for q, shape (nv,)."""
        q = np.asarray(q, dtype=float)
        if self.identity:
            return q
        cfg = q[self._source]
        theta = cfg[self._cos_q]
        cfg[self._cos_q] = np.cos(theta)
        cfg[self._sin_q] = np.sin(theta)
        return cfg

    def angles(self, cfg) -> np.ndarray:
        """The inverse map: q, shape (nv,), of a configuration (continuous angles in (-pi, pi])."""
        cfg = np.asarray(cfg, dtype=float)
        if self.identity:
            return cfg.copy()
        q = np.empty(self.nv)
        q[self._plain_v] = cfg[self._plain_q]
        q[self._angle_v] = np.arctan2(cfg[self._sin_q], cfg[self._cos_q])
        return q


def _lock_joints(model, locked_joints, path: str):
    """Reduce ``model`` with the named joints locked (at their neutral position by default).

    ``locked_joints`` (from :func:`_locked_spec`) holds names, or ``(name, position)`` pairs: a
    1-DoF joint is locked at that coordinate, a continuous joint at that angle, (cos, sin).
    """
    import pinocchio as pin

    names = list(model.names)[1:]
    ids, seen = [], []
    reference = pin.neutral(model)
    for item in locked_joints:
        name, position = item if isinstance(item, tuple) else (item, None)
        if name in seen:
            raise ModelError(f"locked joint {name!r} is listed twice")
        if not isinstance(name, str) or name not in names:
            raise ModelError(
                f"locked joint {name!r} is not a joint of {path} (joints: {', '.join(names)})"
            )
        seen.append(name)
        j = model.getJointId(name)
        ids.append(j)
        if position is None:
            continue
        jm = model.joints[j]
        if is_continuous(jm):
            reference[jm.idx_q : jm.idx_q + 2] = np.cos(position), np.sin(position)
        elif jm.nq == 1 and jm.nv == 1:
            reference[jm.idx_q] = position
        else:
            raise ModelError(
                f"locked joint {name!r} ({jm.shortname()}) has several coordinates: it can "
                "only be locked at its neutral position"
            )
    if not ids:
        return model
    return pin.buildReducedModel(model, ids, reference)


def _check_inertias(model, path: str) -> None:
    """Each body's mass must be positive and its rotational inertia positive semidefinite and
    physically consistent (triangle inequality of the principal moments)."""
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        body = model.names[j]
        if not np.isfinite(inertia.mass) or inertia.mass <= 0:
            raise ModelError(
                f"URDF {path}: the body moved by joint {body!r} has mass "
                f"{inertia.mass}; it must be positive"
            )
        eig = np.linalg.eigvalsh(np.asarray(inertia.inertia))
        if not np.all(np.isfinite(eig)) or eig.min() < -_inertia_tolerance(eig):
            raise ModelError(
                f"URDF {path}: the body moved by joint {body!r} has a physically impossible "
                f"inertia (principal moments {np.round(eig, 9).tolist()})"
            )
        if _violates_triangle(eig):
            raise ModelError(
                f"URDF {path}: the body moved by joint {body!r} has a physically impossible "
                f"inertia (principal moments {np.round(eig, 9).tolist()}, the largest more "
                "than the sum of the other two); balance_inertia = true in [robot] "
                "(from_urdf(..., balance_inertia=True)) moves it to the nearest valid one"
            )


def _check_structure(model, path: str, locked) -> None:
    if model.nv == 0:
        extra = " left after locking joints" if locked else ""
        raise ModelError(f"URDF {path} has no movable joints{extra}")
    bad = [
        f"{model.names[j]} ({model.joints[j].shortname()})"
        for j in range(1, model.njoints)
        if model.nvs[j] != 1 or (model.nqs[j] != 1 and not is_continuous(model.joints[j]))
    ]
    if bad:
        raise ModelError(
            f"URDF {path}: only 1-DoF revolute, continuous or prismatic joints are supported, got "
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
    coordinates : JointCoordinates
        q -> Pinocchio's configuration vector (a continuous joint's angle becomes (cos, sin));
        every call into Pinocchio goes through it.
    source : str
        Absolute path of the URDF.
    locked_joints : tuple of str
    locked_positions : dict
        Position (coordinate, or a continuous joint's angle) of each locked joint locked
        elsewhere than at its neutral position.
    base_parameters : bool
        Whether each row's block holds that row's base parameters (True) or every column the
        row sees (False).
    balance_inertia : bool
        Whether link inertias that break the triangle inequality were moved to the nearest
        valid ones (:func:`from_urdf`).
    inertial_parameters : ndarray, shape (10 * n_bodies,)
        Pinocchio's stacked dynamic parameters pi (not row-decoupled).
    columns : tuple of ndarray
        ``columns[i]``: the columns of the full regressor Y that row i keeps.

    Notes
    -----
    ``parameter_names`` read ``"<row joint>|<body joint>.<parameter>"``; a trailing ``+``
    marks a base parameter that absorbs other columns (p_i = pi_b + beta pi_d).
    """

    def __init__(
        self,
        pin_model,
        *,
        source: str,
        locked_joints=(),
        base_parameters=True,
        name: str | None = None,
        description: str = "",
        balance_inertia=False,
    ):
        _check_structure(pin_model, source, locked_joints)
        _check_inertias(pin_model, source)
        self.pin_model = pin_model
        self.coordinates = JointCoordinates(pin_model)
        self._local = threading.local()  # one pinocchio.Data per thread (shared, cached model)
        self.source = source
        spec = tuple(locked_joints)
        self.locked_joints = tuple(k[0] if isinstance(k, tuple) else k for k in spec)
        self.locked_positions = {k[0]: k[1] for k in spec if isinstance(k, tuple)}
        self.base_parameters = bool(base_parameters)
        self.balance_inertia = bool(balance_inertia)
        #: how a movable ``<mimic>`` joint was taken (:func:`from_urdf`)
        self.mimic = "refuse"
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
        return (
            rng.uniform(-np.pi, np.pi, n),
            rng.normal(0.0, 2.0, n),
            rng.normal(0.0, 2.0, n),
            rng.normal(0.0, 5.0, n),
        )

    def _build_blocks(self) -> None:
        model, n = self.pin_model, self._n
        n_cols = 10 * (model.njoints - 1)
        rng = np.random.default_rng(BASE_PARAMETER_SEED)
        n_samples = max(60, 3 * n_cols)
        W = np.empty((n, n_samples, n_cols))
        for k in range(n_samples):
            W[:, k, :] = self.full_regressor(*self._random_state(rng))
        pi = self.inertial_parameters
        columns, blocks, P_rows, names = [], [], [], []
        start = 0
        for i in range(n):
            joint = i + 1  # nv = 1 for every joint: row i belongs to Pinocchio joint i + 1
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
            P_rows.append(p_i)
            for c, comb in zip(cols_i, combined, strict=True):
                body = self.joint_names[c // 10]
                label = f"{self.joint_names[i]}|{body}.{DYNAMIC_PARAMETER_NAMES[c % 10]}"
                names.append(label + ("+" if comb else ""))
        self.columns = tuple(columns)
        self._blocks = tuple(blocks)
        P = np.concatenate(P_rows)
        P.setflags(write=False)
        self._P = P
        self._names = tuple(names)
        self._rows = np.concatenate([np.full(c.size, i) for i, c in enumerate(columns)])
        self._cols = np.concatenate(columns)
        self._psi_cols = np.arange(P.size)

    # -------------------------------------------------------------------------- interface

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Position limits (lower, upper) of the n joints from the URDF (rad or m), read-only
        arrays; a joint whose limits are infinite or of zero width (the URDF gives none) has
        -inf, inf, and so does every continuous joint (its angle is unbounded). None when no
        joint has limits."""
        # Pinocchio's limits are per configuration entry (nq): read each joint's at its idx_q
        # (a continuous joint's two (cos, sin) entries carry no angle limit)
        lo = np.full(self.dof, -np.inf)
        hi = np.full(self.dof, np.inf)
        for j in range(1, self.pin_model.njoints):
            jm = self.pin_model.joints[j]
            if not is_continuous(jm):
                lo[jm.idx_v] = self.pin_model.lowerPositionLimit[jm.idx_q]
                hi[jm.idx_v] = self.pin_model.upperPositionLimit[jm.idx_q]
        # Pinocchio writes +-inf or +-max double where the URDF has no limit, 0, 0 where absent
        unknown = ~((np.abs(lo) < 1e300) & (np.abs(hi) < 1e300) & (hi > lo))
        if unknown.all():
            return None
        lo[unknown], hi[unknown] = -np.inf, np.inf
        lo.setflags(write=False)
        hi.setflags(write=False)
        return lo, hi

    @property
    def torque_limits(self) -> np.ndarray | None:
        """Actuator limits |tau_i| <= torque_limits[i] of the n joints from the URDF's
        ``<limit effort>`` (N m or N), a read-only array; a joint whose effort is 0, missing or
        not finite has inf (no limit). None when no joint has a limit. The default
        ``torque_limit`` of :class:`adaptarm.realtime.Controller` and of a scenario's plant."""
        eff = np.array(self.pin_model.effortLimit, dtype=float).reshape(-1)[: self.dof]
        known = (eff > 0.0) & (eff < 1e300)
        if eff.shape != (self.dof,) or not known.any():
            return None
        eff[~known] = np.inf
        eff.setflags(write=False)
        return eff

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
                if (
                    len(idx) > 1
                    and np.allclose(P[idx], P[idx[0]], rtol=1e-9, atol=0.0)
                    and abs(P[idx[0]]) > 1e-12
                ):
                    shared.append(tuple(idx))
            self._shared = tuple(shared)
        return self._shared

    def mass_matrix(self, q):
        import pinocchio as pin

        M = pin.crba(self.pin_model, self._data, self.coordinates(q))
        return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle only

    def coriolis_matrix(self, q, qd):
        import pinocchio as pin

        return pin.computeCoriolisMatrix(
            self.pin_model, self._data, self.coordinates(q), np.asarray(qd, float)
        ).copy()

    def gravity(self, q):
        import pinocchio as pin

        return pin.computeGeneralizedGravity(self.pin_model, self._data, self.coordinates(q)).copy()

    def bias(self, q, qd):
        import pinocchio as pin

        return pin.nonLinearEffects(
            self.pin_model, self._data, self.coordinates(q), np.asarray(qd, float)
        ).copy()

    def full_regressor(self, q, qd, qr_d, qr_dd) -> np.ndarray:
        """Slotine-Li regressor Y of all bodies' inertial parameters, shape (n, 10 n_bodies).

        ``full_regressor(q, qd, qr_d, qr_dd) @ inertial_parameters`` equals
        D(q) qr_dd + C(q, qd) qr_d + G(q) (polarisation identity, module docstring).
        """
        import pinocchio as pin

        m, d = self.pin_model, self._data
        q = self.coordinates(q)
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

    def kernel_arrays(self, *, private: bool = False):
        """This robot packed for the compiled kernels of :mod:`adaptarm.models.urdf_kernels`:
        D, C, G, Psi and forward dynamics (:func:`.urdf_kernels.kernel_arrays`)."""
        from .urdf_kernels import kernel_arrays

        return kernel_arrays(self, private=private)

    def _locked_spec(self) -> tuple:
        """``locked_joints`` as :func:`from_urdf` takes it (names, or (name, position) pairs)."""
        pos = self.locked_positions
        return tuple((k, pos[k]) if k in pos else k for k in self.locked_joints)

    def __reduce__(self):
        return (
            _rebuild,
            (
                self.source,
                self._locked_spec(),
                self.base_parameters,
                self.name,
                self.description,
                self.balance_inertia,
                self.mimic,
            ),
        )


def _rebuild(
    source, locked_joints, base_parameters, name, description, balance_inertia=False, mimic="refuse"
):
    with warnings.catch_warnings():  # the balancing was reported where the robot was built
        warnings.simplefilter("ignore")
        robot = from_urdf(
            source,
            locked_joints=locked_joints,
            base_parameters=base_parameters,
            balance_inertia=balance_inertia,
            mimic=mimic,
        )
    if robot.name == name and robot.description == description:
        return robot
    return _named(robot, name, description)


@functools.lru_cache(maxsize=64)
def _named(robot: UrdfRobot, name: str, description: str) -> UrdfRobot:
    """``robot`` under another name and description: a copy that shares its (read-only)
    model, blocks and P, so the base-parameter reduction is not done again."""
    import copy

    out = copy.copy(robot)
    out.name, out.description = name, description
    out._local = threading.local()
    return out


@functools.lru_cache(maxsize=64)
def _cached(
    path: str,
    stamp: tuple,
    locked: tuple,
    base_parameters: bool,
    balance_inertia: bool,
    mimic: str = "refuse",
) -> UrdfRobot:
    model, mimics = _load_pinocchio_model(path, locked, balance_inertia)
    model = _lock_joints(model, locked, path)
    if mimic == "refuse":
        _check_mimic(model, mimics, path)
    robot = UrdfRobot(
        model,
        source=path,
        locked_joints=locked,
        base_parameters=base_parameters,
        balance_inertia=balance_inertia,
    )
    robot.mimic = mimic
    return robot


def _locked_spec(locked_joints) -> tuple:
    """Names (locked at neutral) and hashable (name, position) pairs, from what the user gave:
    a name, a sequence of names or (name, position) pairs, or a mapping name -> position."""
    if isinstance(locked_joints, str):
        return (locked_joints,)
    if isinstance(locked_joints, Mapping):
        items = list(locked_joints.items())
    else:
        try:
            items = list(locked_joints)
        except TypeError:
            raise ModelError("locked_joints must be a list of joint names") from None
    spec = []
    for item in items:
        if not isinstance(item, tuple):
            spec.append(item)
            continue
        if len(item) != 2:
            raise ModelError(f"locked joint {item!r}: give a name or a (name, position) pair")
        name, position = item
        if position is None:
            spec.append(name)
        elif (
            isinstance(position, bool)
            or not isinstance(position, (int, float, np.number))
            or not np.isfinite(position)
        ):
            raise ModelError(
                f"locked joint {name!r}: the position must be a finite number, got {position!r}"
            )
        else:
            spec.append((name, float(position)))
    return tuple(spec)


def from_urdf(
    path,
    *,
    locked_joints=(),
    base_parameters: bool = True,
    balance_inertia: bool = False,
    mimic: str = "refuse",
) -> UrdfRobot:
    """Robot model of a URDF file: D, C, G and the row-decoupled regressor of Eqs. (5)-(7).

    Parameters
    ----------
    path : str or os.PathLike
        URDF file. Only kinematics and inertials are read: mesh files are not needed.
    locked_joints : sequence of str, or mapping of str to float, optional
        Joints to lock (e.g. a gripper's fingers); their links are merged into the parent body
        (``pinocchio.buildReducedModel``). Named in a sequence, a joint is locked at its neutral
        position (0); a mapping ``{name: position}`` locks a 1-DoF joint at that coordinate and
        a continuous joint at that angle, (cos q, sin q) (``None``: neutral).
    base_parameters : bool, default True
        Reduce each row's block to that row's identifiable combinations (module docstring);
        with False the block holds every inertial parameter the row sees.
    balance_inertia : bool, default False
        Move each link inertia whose principal moments break the triangle inequality (the
        largest more than the sum of the other two, often a vendor's rounding) to the nearest
        valid one, as MuJoCo's ``balanceinertia`` does; each change is reported in a warning
        naming the link. Without it such an inertia is a ModelError.
    mimic : {"refuse", "independent"}, default "refuse"
        A ``<mimic>`` joint left movable moves with its leader on the real robot, which this
        model cannot say: ``"refuse"`` makes it a ModelError (lock it instead);
        ``"independent"`` keeps it as an independent actuated joint, as Pinocchio's URDF parser
        does, to study the dynamics of the joints one by one (not to control the robot).

    Returns
    -------
    UrdfRobot
        Cached per (file, modification time, locked joints, base_parameters,
        balance_inertia): loading the same robot again is free.

    Raises
    ------
    ModelError
        If the file is missing, not a regular file, larger than ``URDF_LIMIT`` or not a valid
        URDF, names a locked joint it does not have, has no movable joints, has joints other
        than revolute, continuous or prismatic ones (floating and planar joints must be
        locked), a joint with a zero axis or inverted limits (lower > upper), a ``<mimic>``
        joint that is not locked, or an impossible inertia.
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
    if mimic not in ("refuse", "independent"):
        raise ModelError(f"mimic must be 'refuse' or 'independent', got {mimic!r}")
    locked = _locked_spec(locked_joints)
    return _cached(path, stamp, locked, bool(base_parameters), bool(balance_inertia), mimic)


def _geometry(robot: UrdfRobot):
    """The compiled loop's ``geom`` of a URDF robot (:mod:`adaptarm.models.kernels_urdf`)."""
    from .urdf_kernels import kernel_arrays

    return kernel_arrays(robot, private=True)


def _geometry_key(geom) -> bytes:
    """The robot a ``geom`` packs (:func:`.urdf_kernels.structure_key`)."""
    from .urdf_kernels import structure_key

    return structure_key(geom)


from .kernels import register_kernels  # noqa: E402  (the model registers its kernel set)

register_kernels(
    UrdfRobot,
    "adaptarm.models.kernels_urdf",
    _geometry,
    key=_geometry_key,
    friction="adaptarm.models.kernels_urdf_friction",
)

__all__ = ["UrdfRobot", "from_urdf", "JointCoordinates", "is_continuous", "DYNAMIC_PARAMETER_NAMES"]
