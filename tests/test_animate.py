"""Animation: forward kinematics of the drawn arm, real-time frame timing, the GIF written from
a run folder, and one-line errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from adaptarm import cli
from adaptarm.animate import FPS, Motion, frame_times, planar_points, read_run, render


def test_planar_forward_kinematics():
    l = np.array([1.0, 1.2])
    P = planar_points(l, [[0.0, 0.0], [np.pi / 2, -np.pi / 2], [np.pi / 2, np.pi / 2]])
    np.testing.assert_allclose(P[0], [[0, 0], [1, 0], [2.2, 0]], atol=1e-15)
    np.testing.assert_allclose(P[1], [[0, 0], [0, 1], [1.2, 1]], atol=1e-15)
    np.testing.assert_allclose(P[2], [[0, 0], [0, 1], [-1.2, 1]], atol=1e-15)
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (50, 3))
    P = planar_points([0.5, 0.4, 0.3], q)
    # rigid links: every segment keeps its length; the last link's direction is sum(q)
    np.testing.assert_allclose(
        np.linalg.norm(np.diff(P, axis=1), axis=-1), np.tile([0.5, 0.4, 0.3], (50, 1)), rtol=1e-13
    )
    d = P[:, 3] - P[:, 2]
    np.testing.assert_allclose(
        np.arctan2(d[:, 1], d[:, 0]), np.angle(np.exp(1j * q.sum(axis=1))), atol=1e-12
    )


def test_spatial_points_are_rigid_and_rooted():
    pytest.importorskip("pinocchio")
    from adaptarm.animate import spatial_points
    from adaptarm.models import get_model

    model = get_model("double-pendulum")
    q = np.random.default_rng(1).uniform(-2, 2, (20, model.dof))
    P, parents = spatial_points(model, q)
    assert P.shape == (20, model.dof + 1, 3) and parents[0] == 0
    np.testing.assert_array_equal(P[:, 0], 0.0)
    seg = np.linalg.norm(P[:, 1:] - P[:, [parents[j] for j in range(1, model.dof + 1)]], axis=-1)
    np.testing.assert_allclose(seg, np.tile(seg[0], (20, 1)), rtol=1e-12)  # joint origins rigid


def test_frames_are_real_time_by_default():
    t = np.linspace(0.0, 5.0, 5001)
    idx, speed = frame_times(t)
    assert speed == 1.0 and idx.size == 5 * FPS + 1
    np.testing.assert_allclose(np.diff(t[idx]), 1.0 / FPS, atol=1e-9)
    idx2, _ = frame_times(t, speed=2.0)
    assert idx2.size == 5 * FPS // 2 + 1
    long_t = np.linspace(0.0, 200.0, 20001)
    idx3, speed3 = frame_times(long_t)
    assert idx3.size <= 400 and speed3 > 1.0  # long runs are shown faster, not with 5000 frames


@pytest.fixture()
def run_dir(tmp_path):
    """A small run folder as adaptarm run writes it (scenario.json, timeseries.csv)."""
    t = np.linspace(0.0, 1.0, 101)
    q_d = np.column_stack((t, 2 * t))
    q = q_d - 0.1 * np.exp(-3 * t)[:, None]
    header = "t,q_1,q_d_1,q_2,q_d_2"
    np.savetxt(
        tmp_path / "timeseries.csv",
        np.column_stack((t, q[:, 0], q_d[:, 0], q[:, 1], q_d[:, 1])),
        delimiter=",",
        header=header,
        comments="",
    )
    (tmp_path / "scenario.json").write_text(json.dumps({"robot": {"model": "two-link-paper"}}))
    return tmp_path


def test_animate_command_writes_a_real_time_gif(run_dir, capsys):
    from PIL import Image

    motion = read_run(run_dir)
    assert motion.q.shape == (101, 2) and motion.robot["model"] == "two-link-paper"
    assert cli.main(["animate", str(run_dir)]) == 0
    gif = Image.open(run_dir / "animation.gif")
    assert gif.n_frames == FPS + 1 and gif.info["duration"] == 1000 // FPS
    frames = []
    for k in (0, gif.n_frames - 1):
        gif.seek(k)
        frames.append(np.asarray(gif.convert("RGB"), float))
    assert np.abs(frames[0] - frames[1]).mean() > 0.5  # the arm moved
    assert "wrote" in capsys.readouterr().out
    out = run_dir / "slow.gif"
    assert cli.main(["animate", str(run_dir), "--speed", "0.5", "--out", str(out)]) == 0
    assert Image.open(out).n_frames == 2 * FPS + 1
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".")]  # no temporary left


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--speed", "0"], "--speed must be positive"),
        (["--out", "x.png"], "must be a .gif or an .mp4"),
    ],
)
def test_animate_errors_are_one_line(run_dir, capsys, argv, needle):
    assert cli.main(["animate", str(run_dir), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("adaptarm: error: ") and needle in err and err.count("\n") == 1


def test_animate_missing_folder_and_mp4_without_ffmpeg(tmp_path, run_dir, capsys, monkeypatch):
    assert cli.main(["animate", str(tmp_path / "nope")]) == 2
    assert "not a folder" in capsys.readouterr().err
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert cli.main(["animate", str(run_dir), "--out", str(run_dir / "a.mp4")]) == 2
    assert "needs ffmpeg" in capsys.readouterr().err
    assert not (run_dir / "a.mp4").exists()


def test_render_checks_joint_count(run_dir):
    from adaptarm.animate import AnimationError
    from adaptarm.models import get_model

    m = read_run(run_dir)
    bad = Motion(m.t, np.hstack((m.q, m.q)), m.q_d, m.robot, "x")
    with pytest.raises(AnimationError, match="joints"):
        render(bad, run_dir / "a.gif", model=get_model("two-link-paper"))


def _one_line(err: str) -> bool:
    return err.startswith("adaptarm: error: ") and err.count("\n") == 1


@pytest.mark.parametrize(
    "name, content, needle",
    [
        ("timeseries.csv", "t,q_1,q_d_1,q_2,q_d_2\n", "no rows"),
        ("scenario.json", "{}", '"robot"'),
        ("scenario.json", "not json", "not JSON"),
        ("scenario.json", "[1, 2]", "not an array"),
        ("scenario.json", '{"robot": "two-link-paper"}', "not a string"),
        ("scenario.json", '{"robot": {"model": "nope"}}', "unknown robot model"),
        ("scenario.json", '{"robot": {"model": ["two-link-paper"]}}', "robot.model"),
        (
            "timeseries.csv",
            "t,q_1,q_d_1,q_2,q_d_2\n0,0,0,0,0\n0.5,0,0,0,0\nnan,0,0,0,0\n",
            "not finite",
        ),
        (
            "timeseries.csv",
            "t,q_1,q_d_1,q_2,q_d_2\n0,0,0,0,0\n1,0,0,0,0\n0.5,0,0,0,0\n",
            "t decreases",
        ),
        ("timeseries.csv", "t,q_1,q_d_1,q_2,q_d_2\n0,0,0\n1,0,0\n", "columns"),
    ],
)
def test_an_edited_run_folder_is_one_line_naming_the_file(run_dir, capsys, name, content, needle):
    (run_dir / name).write_text(content)
    assert cli.main(["animate", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and str(run_dir / name) in err and needle in err, err
    assert not (run_dir / "animation.gif").exists()


def test_animate_out_must_be_a_new_file_name(run_dir, capsys):
    mine = run_dir / "mine.gif"
    mine.write_bytes(b"my own animation")
    sub = run_dir / "sub.gif"
    sub.mkdir()
    for out, needle in (
        (mine, "exists"),
        (sub, "is a folder"),
        (run_dir / ("a" * 300 + ".gif"), "longer than"),
    ):
        assert cli.main(["animate", str(run_dir), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert _one_line(err) and needle in err, err
    assert mine.read_bytes() == b"my own animation" and not any(sub.iterdir())
    long = run_dir / ("b" * 248 + ".gif")  # 252 characters: the file system takes it
    assert cli.main(["animate", str(run_dir), "--speed", "4", "--out", str(long)]) == 0
    assert long.read_bytes().startswith(b"GIF8")
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".")]  # no temporary left


# ------------------------------------------------------------------ size, title and payload
def _frames(path, ks):
    from PIL import Image

    gif = Image.open(path)
    out = []
    for k in ks:
        gif.seek(k if k >= 0 else gif.n_frames + k)
        out.append(np.asarray(gif.convert("RGB")).astype(int))
    return gif.size, out


def test_animation_is_at_least_640_pixels_with_the_title_clear_of_the_axes(run_dir):
    info = render(read_run(run_dir), run_dir / "a.gif")
    assert info["width"] >= 640 and info["height"] >= 640
    (w, h), (frame,) = _frames(run_dir / "a.gif", [0])
    assert (w, h) == (info["width"], info["height"])
    dark = frame.sum(axis=2) < 300
    spine = np.flatnonzero(dark.mean(axis=1) > 0.5)[0]  # the axes' top edge
    text_rows = np.flatnonzero(dark[:spine].any(axis=1))
    assert text_rows.size  # the title and the time, above the axes
    assert text_rows[-1] < spine - 5  # with blank rows between them and the axes' edge


def test_the_payload_is_drawn_from_its_time_on(run_dir):
    from adaptarm.animate import payload_points
    from adaptarm.models import get_model

    scn = {
        "robot": {"model": "two-link-paper"},
        "plant": {"payload": {"at": 0.5, "mass": 1.5, "com": [1.2, 0.0, 0.0]}},
    }
    (run_dir / "scenario.json").write_text(json.dumps(scn))
    motion = read_run(run_dir)
    assert motion.payload["at"] == 0.5
    render(motion, run_dir / "p.gif")
    _, (before, after) = _frames(run_dir / "p.gif", [int(0.4 * FPS), -1])
    red = lambda f: int((np.abs(f - [214, 39, 40]).sum(axis=2) < 60).sum())  # noqa: E731
    assert red(after) > red(before) + 50  # the payload and its rod appear at t = 0.5 s
    # where it is drawn: com in the last link's frame, x along link 2 from joint 2
    arm = get_model("two-link-paper")
    from adaptarm.animate import link_lengths

    lengths = link_lengths(arm)
    q = np.array([[0.3, 0.7], [-1.0, 2.0]])
    W = payload_points(arm, q, [1.2, 0.0, 0.0], lengths)
    P = planar_points(lengths, q)
    d = W - P[:, 1]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.2, rtol=1e-12)
    np.testing.assert_allclose(np.arctan2(d[:, 1], d[:, 0]), q.sum(axis=1), atol=1e-12)
    without = Motion(motion.t, motion.q, motion.q_d, motion.robot, "x")
    render(without, run_dir / "n.gif")
    _, (last,) = _frames(run_dir / "n.gif", [-1])
    assert red(last) < red(after) - 50


def test_urdf_robot_in_3d_with_equal_axes_and_the_payload_on_its_last_joint(tmp_path):
    pytest.importorskip("pinocchio")
    from adaptarm.animate import payload_points, spatial_points
    from adaptarm.models import get_model

    model = get_model("double-pendulum")
    q = np.random.default_rng(2).uniform(-2, 2, (10, model.dof))
    com = np.array([0.0, 0.05, 0.1])
    W = payload_points(model, q, com)
    P, _ = spatial_points(model, q)
    np.testing.assert_allclose(
        np.linalg.norm(W - P[:, -1], axis=1), np.linalg.norm(com), rtol=1e-12
    )  # rigidly on the last joint's frame
    t = np.linspace(0.0, 1.0, 51)
    qs = np.column_stack((np.sin(t), np.cos(t)))
    motion = Motion(
        t,
        qs,
        qs,
        {"model": "double-pendulum"},
        "dp",
        payload={"at": 0.5, "mass": 1.0, "com": com.tolist()},
    )
    info = render(motion, tmp_path / "dp.gif")
    assert info["kind"] == "spatial" and info["width"] >= 640
    (w, h), (frame,) = _frames(tmp_path / "dp.gif", [-1])
    # every label inside the frame: nothing drawn on the outermost pixels
    border = np.concatenate((frame[0], frame[-1], frame[:, 0], frame[:, -1]))
    assert (border.sum(axis=1) > 600).all()


@pytest.mark.parametrize("speed", [1.0, 3.0])
def test_time_stamps_made_of_cells_are_the_ones_drawn(run_dir, monkeypatch, speed):
    """Each frame's ``t = ... s`` is put together from its characters, each drawn once per
    place: the GIF is the one of drawing every stamp (at real time and with the speed shown)."""
    import adaptarm.animate as A

    made = []
    real_region = A._Stamps.region
    monkeypatch.setattr(
        A._Stamps,
        "region",
        lambda self, k, avoid=None: made.append(k) or real_region(self, k, avoid),
    )
    motion = read_run(run_dir)
    render(motion, run_dir / "cells.gif", speed=speed)
    assert made  # the stamps were made of cells
    monkeypatch.setattr(A._Stamps, "region", lambda self, k, avoid=None: None)
    render(motion, run_dir / "drawn.gif", speed=speed)
    assert (run_dir / "cells.gif").read_bytes() == (run_dir / "drawn.gif").read_bytes()


def test_a_stamp_whose_size_may_change_is_drawn():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from adaptarm.animate import _Frames, _Stamps

    fig = Figure(figsize=(3, 1), dpi=100)
    text = fig.text(0.9, 0.5, "", ha="right", family="monospace", animated=True)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = _Frames(canvas)
    fixed = [f"t = {x:5.2f} s" for x in np.arange(0, 1, 0.1)]
    moving_end = [f"{x:.2f}" for x in np.arange(0, 1, 0.11)]  # the last character changes
    stamps = _Stamps(canvas, background, text, fixed + moving_end, frames)
    assert all(stamps.region(k) is not None for k in range(len(fixed)))
    assert all(stamps.region(len(fixed) + k) is None for k in range(len(moving_end)))
    box, _ = stamps.region(0)
    assert stamps.region(0, avoid=box) is None  # a moving artist reaches it: drawn
