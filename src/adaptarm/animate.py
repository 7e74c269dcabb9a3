"""Animation of a run: the arm's motion q(t), with the desired motion q_d(t) as a ghost.

Planar arms (the two-link arm of Eq. 25 and :class:`~adaptarm.models.PlanarChain`) are drawn
in their plane from the forward kinematics of their link lengths (absolute link angles
theta_j = q_1 + ... + q_j, joint j+1 at sum_k l_k (cos theta_k, sin theta_k)); URDF robots as a
3-D stick figure through the joint origins that Pinocchio's forward kinematics places
(``data.oMi``). The run is read back from its folder (``timeseries.csv`` and ``scenario.json``),
so any earlier run folder can be animated. GIF through Matplotlib's PillowWriter; MP4 where
ffmpeg is installed. Real time by default: ``fps`` frames per second of wall time, each
``speed / fps`` seconds of simulated time apart.

The animation follows adaptarm's output rule (:mod:`adaptarm.io`): into an adaptarm output
folder (the run's own, or another's) it is installed and recorded in that folder's manifest;
anywhere else it is written atomically as a new file and never over an existing one.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import AdaptarmError

if TYPE_CHECKING:  # (Pillow is imported where the frames are made: the animate extra)
    from PIL import Image


class AnimationError(AdaptarmError):
    """A run folder cannot be animated (missing files, unknown robot, no encoder)."""


#: frames per second of the animation (wall time)
FPS = 25
#: at most this many frames (longer runs are shown faster than real time would need)
MAX_FRAMES = 400


@dataclass(frozen=True)
class Motion:
    """What an animation needs from a run: time, actual and desired joint positions."""

    t: np.ndarray
    q: np.ndarray
    q_d: np.ndarray
    robot: dict
    label: str
    #: the file the robot was read from ("" for the paper study's arm), named in errors
    source: str = ""
    #: the scenario's ``plant.payload`` (``at``, ``mass``, ``com`` in the last link's frame),
    #: drawn from its time on; None without one
    payload: dict | None = None


def read_run(folder, run: str | None = None) -> Motion:
    """Read a run folder: ``timeseries.csv`` + ``scenario.json`` (``adaptarm run``), or the
    paper study's ``timeseries_<run>.csv`` (``run`` default ``adaptive``).

    Raises
    ------
    AnimationError
        One line naming the file and what is wrong with it (not JSON, no robot table, no rows,
        a missing column, a time or joint angle that is not finite, time running backwards).
    """
    folder = Path(folder)
    if not os.path.isdir(folder):
        raise AnimationError(f"{folder}: not a folder")
    if run is None and (folder / "timeseries.csv").exists():
        csv, label = folder / "timeseries.csv", folder.name
        scn_path = folder / "scenario.json"
        if not scn_path.exists():
            raise AnimationError(f"{folder}: has no scenario.json (needed for the robot)")
        (robot, payload), source = _read_scenario(scn_path), str(scn_path)
    else:
        run = run or "adaptive"
        csv, label = folder / f"timeseries_{run}.csv", run
        if not csv.exists():
            raise AnimationError(f"{folder}: has neither timeseries.csv nor timeseries_{run}.csv")
        scn_path = folder / f"scenario_{run}.json"
        if scn_path.exists():
            (robot, payload), source = _read_scenario(scn_path), str(scn_path)
        else:  # the paper study's arm
            robot, payload, source = {"model": "two-link-paper"}, None, ""
    t, q, q_d = _read_table(csv)
    return Motion(t=t, q=q, q_d=q_d, robot=robot, label=label, source=source, payload=payload)


def motion_of(result, label: str) -> Motion:
    """The Motion of a :class:`~adaptarm.simulation.result.Result` (what :func:`read_run` reads
    back from its folder): t, q, q_d, the scenario's robot (the paper's arm without one) and
    its payload."""
    scn = result.scenario or {}
    robot = dict(scn.get("robot") or {"model": "two-link-paper"})
    payload = (scn.get("plant") or {}).get("payload")
    payload = _plain(payload) if payload is not None else None
    return Motion(
        t=np.asarray(result.t),
        q=np.asarray(result.q),
        q_d=np.asarray(result.q_d),
        robot=_plain(robot),
        label=label,
        payload=payload,
    )


def _plain(v):
    """A read-only mapping of a Result as plain dicts and lists."""
    if hasattr(v, "items"):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _json_kind(v) -> str:
    kinds = {
        dict: "an object",
        list: "an array",
        str: "a string",
        bool: "true or false",
        type(None): "null",
        int: "a number",
        float: "a number",
    }
    return kinds.get(type(v), type(v).__name__)


def _read_scenario(path: Path) -> tuple[dict, dict | None]:
    """The ``robot`` table of a run's scenario JSON (validated when the model is built) and
    its ``plant.payload`` (None where there is none or it is not a table with a time)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise AnimationError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise AnimationError(f"{path}: is not text (UTF-8)") from None
    try:
        scn = json.loads(text)
    except ValueError as exc:
        raise AnimationError(f"{path}: is not JSON ({exc})") from None
    except RecursionError:
        raise AnimationError(f"{path}: is nested too deeply to be a scenario") from None
    if not isinstance(scn, dict):
        raise AnimationError(
            f"{path}: must hold the scenario as a JSON object, not {_json_kind(scn)}"
        )
    if "robot" not in scn:
        raise AnimationError(f'{path}: has no "robot" (the scenario\'s robot table)')
    robot = scn["robot"]
    if not isinstance(robot, dict):
        raise AnimationError(
            f'{path}: "robot" must be an object such as '
            f'{{"model": "two-link-paper"}}, not {_json_kind(robot)}'
        )
    plant = scn.get("plant")
    payload = plant.get("payload") if isinstance(plant, dict) else None
    if not (isinstance(payload, dict) and _payload_ok(payload)):
        payload = None
    return robot, payload


def _payload_ok(payload: dict) -> bool:
    """A payload table the animation can draw: a finite time and a com of 3 numbers."""
    at, com = payload.get("at"), payload.get("com")
    return (
        isinstance(at, (int, float))
        and np.isfinite(at)
        and isinstance(com, list)
        and len(com) == 3
        and all(isinstance(c, (int, float)) and np.isfinite(c) for c in com)
    )


def _read_table(csv: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, q and q_d of a run's time series (finite, t never decreasing, at least one row)."""
    try:
        with open(csv, encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": reported below
            data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
    except OSError as exc:
        raise AnimationError(f"{csv}: cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:  # a bad number, ragged rows or bytes that are not text
        raise AnimationError(f"{csv}: not a numeric table ({str(exc).splitlines()[0]})") from None
    col = {name: i for i, name in enumerate(header)}
    n = sum(1 for h in header if h.startswith("q_") and h[2:].isdigit())
    if (
        "t" not in col
        or n == 0
        or any(f"q_{i}" not in col or f"q_d_{i}" not in col for i in range(1, n + 1))
    ):
        raise AnimationError(f"{csv}: needs columns t, q_1.., q_d_1..")
    if data.shape[0] == 0:
        raise AnimationError(f"{csv}: has a header but no rows")
    if data.shape[1] != len(header):
        raise AnimationError(
            f"{csv}: its rows have {data.shape[1]} columns, its header {len(header)}"
        )
    t = data[:, col["t"]]
    q = data[:, [col[f"q_{i}"] for i in range(1, n + 1)]]
    q_d = data[:, [col[f"q_d_{i}"] for i in range(1, n + 1)]]
    bad = ~(np.isfinite(t) & np.isfinite(q).all(axis=1) & np.isfinite(q_d).all(axis=1))
    if bad.any():
        k = int(np.argmax(bad))
        raise AnimationError(
            f"{csv}: line {k + 2} (t = {t[k]:g}) holds a time or joint angle "
            "that is not finite; it cannot be drawn"
        )
    back = np.diff(t) < 0
    if back.any():
        k = int(np.argmax(back)) + 1
        raise AnimationError(
            f"{csv}: t decreases at line {k + 2} (t = {t[k]:g} after {t[k - 1]:g})"
        )
    return t, q, q_d


# ---------------------------------------------------------------------------------- kinematics
def planar_points(lengths, q) -> np.ndarray:
    """Joint positions of a planar chain, shape (N, n + 1, 2): base, joints 2..n, tip.

    theta_j = q_1 + ... + q_j (relative joint angles, measured from the x axis; gravity along
    -y, as in Eq. 25), p_{j+1} = p_j + l_j (cos theta_j, sin theta_j).
    """
    q = np.atleast_2d(np.asarray(q, float))
    theta = np.cumsum(q, axis=1)
    steps = np.stack((np.cos(theta), np.sin(theta)), axis=-1) * np.asarray(lengths, float)[:, None]
    base = np.zeros((q.shape[0], 1, 2))
    return np.concatenate((base, np.cumsum(steps, axis=1)), axis=1)


def link_lengths(model) -> np.ndarray | None:
    """Link lengths of a planar model (None when it is not planar or has no geometry)."""
    from .models import PlanarChain, TwoLinkPlanar

    if isinstance(model, PlanarChain):
        return np.asarray(model.lengths, float)
    if isinstance(model, TwoLinkPlanar):
        phys = model.physical or {}
        if "l1" in phys:
            return np.array([phys["l1"], phys.get("l2", 2.0 * phys["lc2"])], float)
        return np.ones(2)  # parameters only: unit links show the angles
    return None


def spatial_points(model, q) -> tuple[np.ndarray, list[int]]:
    """Joint origins of a URDF robot from Pinocchio's forward kinematics, (N, n + 1, 3), with
    the base (the universe frame's origin) first; and each joint's parent index."""
    from ._extras import require

    pin = require("pinocchio", "urdf", "animating a URDF robot")
    base = getattr(model, "base", model)
    pm = base.pin_model
    data = pm.createData()
    q = np.atleast_2d(np.asarray(q, float))
    out = np.zeros((q.shape[0], pm.njoints, 3))
    for k, qk in enumerate(q):
        pin.forwardKinematics(pm, data, qk)
        for j in range(1, pm.njoints):
            out[k, j] = data.oMi[j].translation
    return out, [int(p) for p in pm.parents]


# -------------------------------------------------------------------------------------- frames
def frame_times(
    t: np.ndarray, speed: float = 1.0, fps: int = FPS, max_frames: int = MAX_FRAMES
) -> tuple[np.ndarray, float]:
    """Indices into ``t`` of the frames (``speed / fps`` s of simulated time apart) and the
    speed actually used (raised where the run would need more than ``max_frames``)."""
    span = float(t[-1] - t[0])
    if span <= 0:
        return np.array([0]), speed
    speed = max(speed, span * fps / max(max_frames - 1, 1))
    times = t[0] + np.arange(0.0, span + 1e-12, speed / fps)
    idx = np.clip(np.searchsorted(t, times - 1e-12), 0, t.size - 1)
    return idx, speed


def _check_out(path: Path) -> str:
    """The format of the animation file ``path`` (``"gif"`` or ``"mp4"``); AnimationError if
    it cannot be one: a folder, a name the file system does not take, another suffix."""
    import shutil

    try:
        limit = os.pathconf(path.parent if os.path.isdir(path.parent) else ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if len(os.fsencode(path.name)) > limit:
        raise AnimationError(
            f"--out {path.name[:40]}...: the file name is longer than the "
            f"{limit} bytes the file system allows"
        )
    if os.path.isdir(path):
        raise AnimationError(
            f"--out {path}: is a folder; give the animation's file name (.gif or .mp4)"
        )
    suffix = path.suffix.lower()
    if suffix == ".gif":
        return "gif"
    if suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise AnimationError(
                f"--out {path}: MP4 needs ffmpeg, which is not installed (write a .gif instead)"
            )
        return "mp4"
    raise AnimationError(f"--out {path}: the animation must be a .gif or an .mp4 file")


def _rgb(canvas):
    """The canvas's pixels now, as an RGB Pillow image (its own copy)."""
    from PIL import Image

    buf = canvas.buffer_rgba()
    h, w = buf.shape[:2]
    return Image.frombuffer("RGBA", (w, h), buf, "raw", "RGBA", 0, 1).convert("RGB")


def _save_gif(frames: _Frames, path: str, fps: int) -> None:
    """The frames as a looping GIF with one shared palette (Pillow; each frame stored as its
    difference from the one before). The background is quantised once, each frame's regions
    on their own."""
    from PIL import Image

    w, h = frames.width, frames.height
    n = len(frames)
    sample = Image.new("RGB", (w, 3 * h))
    for k, i in enumerate((0, n // 2, n - 1)):
        sample.paste(frames.image(i), (0, k * h))
    palette = sample.quantize(colors=64, method=Image.Quantize.FASTOCTREE)
    base = frames.background.quantize(palette=palette, dither=Image.Dither.NONE)
    quant = [frames.image(k, base) for k in range(n)]
    quant[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=quant[1:],
        duration=round(1000 / fps),
        loop=0,
        optimize=False,
    )


def _save_mp4(frames: _Frames, path: str, fps: int) -> None:
    """The frames as H.264 MP4 through ffmpeg (raw RGB on its standard input)."""
    import subprocess

    w, h = frames.width, frames.height
    h2, w2 = h - h % 2, w - w % 2  # yuv420p needs even sizes
    cmd = [
        "ffmpeg",
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{w2}x{h2}",
        "-r",
        str(fps),
        "-i",
        "-",
        "-an",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-f",
        "mp4",
        path,
    ]
    data = b"".join(frames.image(k).crop((0, 0, w2, h2)).tobytes() for k in range(len(frames)))
    proc = subprocess.run(cmd, input=data, capture_output=True)
    if proc.returncode:
        msg = proc.stderr.decode(errors="replace").strip().splitlines()
        raise AnimationError(f"ffmpeg failed: {msg[-1] if msg else proc.returncode}")


def _model(motion: Motion):
    """The robot of ``motion``, its table validated as a scenario's ``[robot]``; errors name
    the file it came from."""
    from .errors import ModelError, ScenarioError
    from .scenario import _validate_robot

    base = os.path.dirname(motion.source) if motion.source else None
    try:
        return _validate_robot(motion.robot, base)[1]
    except (ScenarioError, ModelError) as exc:
        raise AnimationError(f"{motion.source or 'the robot'}: {exc}") from None


#: the animation's size, inches, and resolution: 660 x 660 pixels
SIZE_IN = 6.6
ANIM_DPI = 100
#: the band above the axes that holds the title and the time, inches
TITLE_BAND_IN = 0.55


def payload_points(model, q, com, lengths=None) -> np.ndarray:
    """Where a payload's centre of mass ``com`` (in the last link's frame, m) is at each row of
    ``q``: (N, 2) for a planar arm (x along the last link from its joint, y across it),
    (N, 3) for a URDF robot (the frame of its last joint, Pinocchio's ``oMi``)."""
    q = np.atleast_2d(np.asarray(q, float))
    com = np.asarray(com, float)
    if lengths is not None:
        P = planar_points(lengths, q)
        theta = np.cumsum(q, axis=1)[:, -1]
        c, s = np.cos(theta), np.sin(theta)
        return P[:, -2] + np.stack((c * com[0] - s * com[1], s * com[0] + c * com[1]), axis=-1)
    from ._extras import require

    pin = require("pinocchio", "urdf", "animating a URDF robot")
    pm = getattr(model, "base", model).pin_model
    data = pm.createData()
    out = np.zeros((q.shape[0], 3))
    last = pm.njoints - 1
    for k, qk in enumerate(q):
        pin.forwardKinematics(pm, data, qk)
        M = data.oMi[last]
        out[k] = M.rotation @ com + M.translation
    return out


def _chains(parents: list[int]) -> list[list[int]]:
    """One polyline per chain from the base: each leaf walked up to the root."""
    leaves = [j for j in range(len(parents)) if j not in parents[1:]]
    chains = []
    for leaf in leaves:
        path, j = [leaf], leaf
        while j != 0:
            j = parents[j]
            path.append(j)
        chains.append(path[::-1])
    return chains


def render(motion: Motion, out, *, speed: float = 1.0, fps: int = FPS, model=None) -> dict:
    """Render ``motion`` into the new file ``out`` (.gif or .mp4), atomically and never over an
    existing file (:func:`adaptarm.io.write_new`); returns what was drawn (frames, fps, speed,
    kind, width and height in pixels).

    The frame is :data:`SIZE_IN` inches square at :data:`ANIM_DPI` (660 pixels), the title and
    the time in a band of their own above the axes; planar arms in their plane, URDF robots in
    3-D with equal axes. The payload (``motion.payload``) is drawn from its time on. The
    static part of the figure (axes, grid, legend, title) is drawn once; each frame redraws
    only the arm, its ghost, the payload and the time (Matplotlib blitting), then the frames
    are encoded.
    """
    from matplotlib.figure import Figure

    from . import style as S

    if not (speed > 0 and np.isfinite(speed)):
        raise AnimationError(f"--speed must be positive and finite, got {speed}")
    from .io import check_new, write_new

    out = Path(out)
    fmt = _check_out(out)
    check_new(out, f"--out {out}")
    if model is None:
        model = _model(motion)
    if model.dof != motion.q.shape[1]:
        raise AnimationError(
            f"the robot has {model.dof} joints, the time series {motion.q.shape[1]}"
        )
    idx, used_speed = frame_times(motion.t, speed, fps)
    lengths = link_lengths(model)
    pay = motion.payload
    with S.context():
        fig = Figure(figsize=(SIZE_IN, SIZE_IN), dpi=ANIM_DPI)
        top = 1 - TITLE_BAND_IN / SIZE_IN
        if lengths is not None:
            P, Pd = planar_points(lengths, motion.q[idx]), planar_points(lengths, motion.q_d[idx])
            kind = "planar"
            ax = fig.add_axes((0.13, 0.09, 0.84, top - 0.11))
            reach = float(np.sum(lengths)) * 1.08
            if pay is not None:
                reach = max(reach, float(np.sum(lengths[:-1]) + np.hypot(*pay["com"][:2])) * 1.08)
            ax.set_xlim(-reach, reach)
            ax.set_ylim(-reach, reach)
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            (ghost,) = ax.plot([], [], "o--", color="0.6", lw=3, alpha=0.6, label="desired")
            (arm,) = ax.plot([], [], "o-", color="C0", lw=4, ms=7, label="actual")
            moving = [ghost, arm]

            def draw(k):
                ghost.set_data(Pd[k, :, 0], Pd[k, :, 1])
                arm.set_data(P[k, :, 0], P[k, :, 1])
        else:
            kind = "spatial"
            P, parents = spatial_points(model, motion.q[idx])
            Pd, _ = spatial_points(model, motion.q_d[idx])
            ax = fig.add_axes((0.0, 0.0, 1.0, top), projection="3d")
            allp = np.concatenate((P.reshape(-1, 3), Pd.reshape(-1, 3)))
            c = 0.5 * (allp.max(0) + allp.min(0))
            r = 0.55 * float(np.max(allp.max(0) - allp.min(0))) + 1e-3
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[1] - r, c[1] + r)
            ax.set_zlim(c[2] - r, c[2] + r)
            ax.set_box_aspect((1.0, 1.0, 1.0), zoom=0.82)  # equal axes, room for the labels
            ax.set_xlabel("x [m]", labelpad=6)
            ax.set_ylabel("y [m]", labelpad=6)
            ax.set_zlabel("z [m]", labelpad=6)
            chains = _chains(parents)
            ghosts = [
                ax.plot([], [], [], "o--", color="0.6", lw=2, alpha=0.6, ms=3)[0] for _ in chains
            ]
            arms = [ax.plot([], [], [], "o-", color="C0", lw=3, ms=4)[0] for _ in chains]
            ghosts[0].set_label("desired")
            arms[0].set_label("actual")
            moving = ghosts + arms

            def draw(k):
                for ch, g, a in zip(chains, ghosts, arms, strict=True):
                    g.set_data_3d(Pd[k, ch, 0], Pd[k, ch, 1], Pd[k, ch, 2])
                    a.set_data_3d(P[k, ch, 0], P[k, ch, 1], P[k, ch, 2])

        if pay is not None:
            at = float(pay["at"])
            W = payload_points(model, motion.q[idx], pay["com"], lengths)
            tip = P[:, -2] if kind == "planar" else P[:, -1]  # the last link's joint
            mass = pay.get("mass")
            text = f"payload{f' {mass:g} kg' if isinstance(mass, (int, float)) else ''}"
            dims = 2 if kind == "planar" else 3
            empty: list[list[float]] = [[]] * dims
            rod = ax.plot(*empty, "-", color="C3", lw=2)[0]  # from the last joint to the payload
            carried = ax.plot(
                *empty, "s", color="C3", ms=10 if dims == 2 else 8, label=f"{text} (t ≥ {at:g} s)"
            )[0]
            moving += [rod, carried]
            shown = motion.t[idx] >= at
            base_draw = draw

            def put(line, xyz):
                if dims == 2:
                    line.set_data(*xyz)
                else:
                    line.set_data_3d(*xyz)

            def draw(k):
                base_draw(k)
                if not shown[k]:
                    put(rod, empty)
                    put(carried, empty)
                    return
                put(rod, [np.array([tip[k, d], W[k, d]]) for d in range(dims)])
                put(carried, [W[k, d : d + 1] for d in range(dims)])

        ax.legend(loc="upper right", fontsize=8.5)
        name = motion.robot.get("model") or Path(str(motion.robot.get("urdf", "robot"))).stem
        fig.text(
            0.02,
            1 - 0.1 / SIZE_IN,
            f"adaptarm: {name}, {motion.label}",
            fontsize=12,
            va="top",
            ha="left",
        )
        stamp = fig.text(
            0.98, 1 - 0.12 / SIZE_IN, "", fontsize=11, va="top", ha="right", family="monospace"
        )
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        canvas = FigureCanvasAgg(fig)
        for artist in (*moving, stamp):
            artist.set_animated(True)
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        frames = _Frames(canvas)
        renderer = canvas.get_renderer()
        rate = f"  ({used_speed:.3g}x)" if abs(used_speed - 1.0) > 1e-9 else ""
        texts = [f"t = {motion.t[i]:5.2f} s{rate}" for i in idx]
        stamps = _Stamps(canvas, background, stamp, texts, frames)
        for k in range(len(idx)):
            canvas.restore_region(background)
            draw(k)
            for artist in moving:
                ax.draw_artist(artist)
            arm_box = _union([a.get_window_extent(renderer) for a in moving])
            cached = stamps.region(k, frames._box(arm_box))
            if cached is not None:
                frames.add([arm_box], [cached])
                continue
            stamp.set_text(texts[k])
            fig.draw_artist(stamp)
            frames.add([arm_box, stamp.get_window_extent(renderer)])
    write_new(out, lambda tmp: (_save_gif if fmt == "gif" else _save_mp4)(frames, tmp, fps))
    return {
        "frames": int(len(idx)),
        "fps": fps,
        "speed": used_speed,
        "kind": kind,
        "file": str(out),
        "width": frames.width,
        "height": frames.height,
    }


def _union(boxes):
    from matplotlib.transforms import Bbox

    boxes = [b for b in boxes if np.all(np.isfinite(b.get_points())) and b.width >= 0]
    return Bbox.union(boxes) if boxes else None


class _Frames:
    """The frames of an animation drawn by blitting: the background once, and of each frame
    only the regions its moving artists cover (all else is the background)."""

    #: pixels added around each region (line widths, markers, antialiasing)
    PAD = 8

    def __init__(self, canvas):
        self.background = _rgb(canvas)
        self.width, self.height = self.background.size
        self.regions: list[list[tuple[tuple[int, int, int, int], Image.Image]]] = []
        self._canvas = canvas

    def _box(self, bbox) -> tuple[int, int, int, int] | None:
        if bbox is None:
            return None
        (x0, y0), (x1, y1) = bbox.get_points()
        p, w, h = self.PAD, self.width, self.height
        box = (
            max(0, int(np.floor(x0)) - p),
            max(0, int(np.floor(h - y1)) - p),
            min(w, int(np.ceil(x1)) + p),
            min(h, int(np.ceil(h - y0)) + p),
        )
        return box if box[2] > box[0] and box[3] > box[1] else None

    def add(self, bboxes, regions=()) -> None:
        """Record the canvas now: the pixels inside ``bboxes`` (display coordinates), then
        ``regions`` as they are (``(box, RGB image)`` pairs, pasted over those)."""
        from PIL import Image

        buf = self._canvas.buffer_rgba()
        whole = Image.frombuffer("RGBA", (self.width, self.height), buf, "raw", "RGBA", 0, 1)
        boxes = [b for b in (self._box(bb) for bb in bboxes) if b is not None]
        self.regions.append([(b, whole.crop(b).convert("RGB")) for b in boxes] + list(regions))

    def __len__(self) -> int:
        return len(self.regions)

    def image(self, k: int, background=None):
        """Frame ``k`` as a Pillow image (on ``background``: the RGB one by default, or the
        same quantised, with the regions quantised to its palette)."""
        base = self.background if background is None else background
        out = base.copy()
        for box, img in self.regions[k]:
            if background is not None and base.mode == "P":
                img = img.quantize(palette=base, dither=0)
            out.paste(img, box[:2])
        return out


def _overlap(a, b) -> bool:
    """Whether pixel boxes ``(x0, y0, x1, y1)`` ``a`` and ``b`` share a pixel."""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


class _Stamps:
    """The time stamps of the frames (one line of monospace text each, such as
    ``t =  1.24 s``), drawn by Matplotlib once per character shown at each place instead of
    once per frame.

    The stamps of one length whose first and last characters never change keep their size and
    place, each character its cell: a stamp is the one with blanks at the places that change,
    plus, at each such place, what drawing its own character there adds (its glyph, alone on
    the figure's background). Stamps that do not keep their size, and a frame whose moving
    artists reach the stamp, are drawn as they are (:meth:`region` gives None)."""

    def __init__(self, canvas, background, text, texts: list[str], frames: _Frames):
        self._texts = texts
        self._parts: dict[int, tuple] = {}  # length -> (box, base, {(place, char): delta})
        by_length: dict[int, list[str]] = {}
        for s in texts:
            by_length.setdefault(len(s), []).append(s)
        renderer = canvas.get_renderer()
        fig = text.get_figure()

        def render(s: str):
            canvas.restore_region(background)
            text.set_text(s)
            fig.draw_artist(text)
            box = frames._box(text.get_window_extent(renderer))
            if box is None:
                return None, None
            x0, y0, x1, y1 = box
            pixels = np.asarray(canvas.buffer_rgba())[y0:y1, x0:x1, :3].astype(np.int16)
            return box, pixels

        for n, group in by_length.items():
            if len(group) < 4:  # as many draws either way
                continue
            places = [i for i in range(n) if len({s[i] for s in group}) > 1]
            if not places or places[0] == 0 or places[-1] == n - 1:
                continue  # the first or last character changes: so may the size
            blank = list(group[0])
            for i in places:
                blank[i] = " "
            box, base = render("".join(blank))
            if box is None:
                continue
            deltas = {}
            for i in places:
                for c in sorted({s[i] for s in group} - {" "}):
                    one = blank.copy()
                    one[i] = c
                    b, pixels = render("".join(one))
                    if b != box:
                        break
                    deltas[i, c] = pixels - base
                else:
                    continue
                break
            else:
                self._parts[n] = (box, base, deltas)
        canvas.restore_region(background)
        text.set_text("")

    def region(self, k: int, avoid=None):
        """The stamp of frame ``k`` as ``(box, RGB image)``, or None: it is to be drawn (not
        made of cells, or ``avoid``, a pixel box that moving artists cover, reaches it)."""
        from PIL import Image

        s = self._texts[k]
        parts = self._parts.get(len(s))
        if parts is None:
            return None
        box, base, deltas = parts
        if avoid is not None and _overlap(box, avoid):
            return None
        pixels = base.copy()
        for (i, c), delta in deltas.items():
            if s[i] == c:
                pixels += delta
        rgb = np.clip(pixels, 0, 255).astype(np.uint8)
        return box, Image.fromarray(rgb, "RGB")


def animate_folder(folder, *, out=None, speed: float = 1.0, run: str | None = None) -> dict:
    """Animate the run in ``folder`` into ``out`` (default ``folder/animation.gif``).

    Into an adaptarm output folder (``folder`` itself, or any other) the file is installed and
    recorded in that folder's manifest (:func:`adaptarm.io.add_to_output`), replacing only an
    animation adaptarm recorded there; beside the run's own report.html it is embedded into it.
    Anywhere else ``out`` must be a new file.

    Returns
    -------
    dict
        frames, fps, speed, kind, file (as given) and embedded (whether report.html was
        refreshed).

    Raises
    ------
    AnimationError, OutputError
        One line: the run folder cannot be read, or ``out`` is refused.
    """
    from .io import add_to_output, check_new, output_root
    from .report_html import ANIMATION, REPORT, refresh_animation

    motion = read_run(folder, run)
    folder = Path(folder)
    target = Path(out) if out is not None else folder / ANIMATION
    _check_out(target)
    root = output_root(target)
    if root is None:
        if not target.parent.is_dir():
            raise AnimationError(f"--out {target}: folder {target.parent} does not exist")
        check_new(target, f"--out {target}")
        info = render(motion, target, speed=speed, model=_model(motion))
        return {**info, "embedded": False}
    rel = Path(os.path.abspath(target)).relative_to(root).as_posix()
    model = _model(motion)
    with add_to_output(root) as own, own.staged() as stage:
        embed = (
            rel == ANIMATION and own.has(REPORT) and os.path.samefile(root, folder)
        )  # the run's own report, no other
        (stage / rel).parent.mkdir(parents=True, exist_ok=True)
        info = render(motion, stage / rel, speed=speed, model=model)
        if embed:
            import shutil

            shutil.copyfile(root / REPORT, stage / REPORT)
            refresh_animation(stage)
    return {**info, "file": str(target), "embedded": embed}


__all__ = [
    "animate_folder",
    "render",
    "read_run",
    "motion_of",
    "payload_points",
    "planar_points",
    "spatial_points",
    "frame_times",
    "Motion",
    "AnimationError",
    "FPS",
]
