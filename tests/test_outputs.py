"""Output folders: adaptarm writes, replaces or resumes only a folder it made (its manifest),
the swap into place never removes what appeared meanwhile, a failed command leaves nothing,
outputs get the user's permissions, and sweep workers end with their parent."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from adaptarm import cli
from adaptarm.paper import paper_scenario_path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SCENARIO = paper_scenario_path().read_text().replace("duration = 5.0", "duration = 0.2")


def _cli(capsys, *argv):
    capsys.readouterr()
    code = cli.main([str(a) for a in argv])
    return code, capsys.readouterr().err


def _one_line_error(code, err):
    # the one-off notice of a cold compile cache is not part of the error
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("adaptarm: compiling")]
    return code == 2 and len(lines) == 1 and lines[0].startswith("adaptarm: error: ")


def _tree(folder: Path) -> dict:
    """Every entry under ``folder`` with its bytes (None for a folder)."""
    return {
        p.relative_to(folder).as_posix(): (None if p.is_dir() else p.read_bytes())
        for p in sorted(folder.rglob("*"))
    }


def _sweep_file(tmp_path, runs=4, chunk=2, name="s.toml", duration=0.2):
    p = tmp_path / name
    p.write_text(
        f'base = "{EXAMPLES / "paper.toml"}"\nruns = {runs}\nseed = 1\nchunk_size = {chunk}\n'
        f'[set]\n"simulation.mode" = "sampled"\n"simulation.duration" = {duration}\n'
        '"simulation.substeps" = 1\n'
        '[vary]\n"plant.input_scaling" = { uniform = [0.3, 1.5] }\n'
    )
    return p


@pytest.fixture
def scn(tmp_path):
    p = tmp_path / "scn.toml"
    p.write_text(SCENARIO)
    return p


# ----------------------------------------------------------------------- one rule, manifests
def test_only_a_folder_matching_its_manifest_is_replaced(tmp_path, scn, capsys):
    out = tmp_path / "o"
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0  # its own: replaced

    (out / "notes.txt").write_text("mine")  # a file the user added
    before = _tree(out)
    code, err = _cli(capsys, "run", scn, "--out", out, "--no-plots")
    assert _one_line_error(code, err) and "notes.txt" in err
    assert _tree(out) == before
    (out / "notes.txt").unlink()

    (out / "metrics.json").write_text('{"edited": true}\n')  # a file the user changed
    code, err = _cli(capsys, "run", scn, "--out", out, "--no-plots")
    assert _one_line_error(code, err) and "metrics.json (changed" in err
    assert json.loads((out / "metrics.json").read_text()) == {"edited": True}

    lines = (out / ".adaptarm-output").read_text().splitlines()  # what the manifest holds
    head = json.loads(lines[0])
    assert head["kind"] == "run" and head["adaptarm"]
    listed = {json.loads(x).get("file") for x in lines[1:]}
    assert listed == {"metrics.json", "timeseries.csv", "scenario.json", "run.json", "report.html"}


def test_a_bare_marker_does_not_make_a_folder_adaptarm_output(tmp_path, scn, capsys):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / ".adaptarm-output").touch()
    (victim / "thesis.tex").write_text("chapter 1")
    code, err = _cli(capsys, "run", scn, "--out", victim, "--no-plots")
    assert _one_line_error(code, err) and "thesis.tex" in err
    assert sorted(p.name for p in victim.iterdir()) == [".adaptarm-output", "thesis.tex"]
    assert (victim / "thesis.tex").read_text() == "chapter 1"
    old = tmp_path / "old"  # the marker of an adaptarm without manifests, a user's file beside
    old.mkdir()
    (old / ".adaptarm-output").write_text("written by adaptarm; this folder may be replaced\n")
    (old / "notes.txt").write_text("mine")
    before = _tree(old)
    code, err = _cli(capsys, "run", scn, "--out", old, "--no-plots")
    assert _one_line_error(code, err) and "without manifests" in err
    assert _tree(old) == before


def test_out_must_not_be_cwd_root_home_a_parent_or_a_file(tmp_path, scn, capsys, monkeypatch):
    home = tmp_path / "home"
    work = home / "work"
    work.mkdir(parents=True)
    (home / "mine.txt").write_text("x")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(work)
    (work / "file").write_text("x")
    os.symlink(tmp_path, work / "link")
    sweep = _sweep_file(tmp_path)
    for bad in (".", "/", "~", str(home), "..", "file", "link"):
        for argv in (
            ["run", scn, "--out", bad, "--no-plots"],
            [
                "sweep",
                sweep,
                "--out",
                bad,
                "--resume",
                "--workers",
                "1",
                "--no-progress",
                "--no-plots",
            ],
        ):
            code, err = _cli(capsys, *argv)
            assert _one_line_error(code, err), (bad, argv[0], err)
    assert sorted(p.name for p in work.iterdir()) == ["file", "link"]
    assert sorted(p.name for p in home.iterdir()) == ["mine.txt", "work"]


# ----------------------------------------------------------------------- --resume
def test_resume_only_on_a_folder_of_the_same_sweep(tmp_path, scn, capsys, monkeypatch):
    sweep = _sweep_file(tmp_path)
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "runs.parquet").write_text("mine\n")
    args = ["--workers", "1", "--no-progress", "--no-plots"]
    code, err = _cli(capsys, "sweep", sweep, "--out", victim, "--resume", *args)
    assert _one_line_error(code, err) and "runs.parquet" in err
    assert _tree(victim) == {"runs.parquet": b"mine\n"}

    assert _cli(capsys, "run", scn, "--out", tmp_path / "r", "--no-plots")[0] == 0
    before = _tree(tmp_path / "r")
    code, err = _cli(capsys, "sweep", sweep, "--out", tmp_path / "r", "--resume", *args)
    assert _one_line_error(code, err) and "run output" in err
    assert _tree(tmp_path / "r") == before

    out = tmp_path / "sw"
    assert _cli(capsys, "sweep", sweep, "--out", out, *args)[0] == 0
    assert json.loads((out / ".adaptarm-output").read_text().splitlines()[0])["fingerprint"]
    other = _sweep_file(tmp_path, runs=6, name="other.toml")
    before = _tree(out)
    code, err = _cli(capsys, "sweep", other, "--out", out, "--resume", *args)
    assert _one_line_error(code, err) and "different sweep" in err
    code, err = _cli(capsys, "run", scn, "--out", out, "--no-plots")  # a run never replaces it
    assert _one_line_error(code, err) and "sweep" in err
    assert _tree(out) == before
    assert _cli(capsys, "sweep", sweep, "--out", out, "--resume", *args)[0] == 0


# ----------------------------------------------------------------------- the swap
def test_a_folder_appearing_at_out_during_the_run_survives(tmp_path, scn, capsys, monkeypatch):
    import adaptarm.commands._outputs as outputs

    out = tmp_path / "o"
    real = outputs.write_run

    def racing(folder, result, **kw):  # the user makes the folder while adaptarm writes
        metrics = real(folder, result, **kw)
        out.mkdir()
        (out / "thesis.tex").write_text("chapter 1")
        return metrics

    monkeypatch.setattr(outputs, "write_run", racing)
    code, err = _cli(capsys, "run", scn, "--out", out, "--no-plots")
    assert _one_line_error(code, err) and "appeared" in err
    assert _tree(out) == {"thesis.tex": b"chapter 1"}
    kept = tmp_path / "o.adaptarm-new"
    assert str(kept) in err and (kept / "metrics.json").exists()


def test_a_file_added_to_an_earlier_output_during_the_run_survives(
    tmp_path, scn, capsys, monkeypatch
):
    import adaptarm.commands._outputs as outputs

    out = tmp_path / "o"
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0
    before = _tree(out)
    real = outputs.write_run

    def racing(folder, result, **kw):
        metrics = real(folder, result, **kw)
        (out / "thesis.tex").write_text("chapter 1")  # checked before the run: it was not here
        return metrics

    monkeypatch.setattr(outputs, "write_run", racing)
    code, err = _cli(capsys, "run", scn, "--out", out, "--no-plots")
    assert _one_line_error(code, err) and "thesis.tex" in err
    assert _tree(out) == {**before, "thesis.tex": b"chapter 1"}  # put back as it was


def test_a_file_appearing_in_a_sweep_folder_is_never_overwritten(tmp_path, capsys, monkeypatch):
    import adaptarm.sweep as sweep_mod

    out = tmp_path / "sw"
    real = sweep_mod.summarize

    def racing(table, spec):
        (out / "runs.parquet").write_text("mine\n")
        return real(table, spec)

    monkeypatch.setattr(sweep_mod, "summarize", racing)
    code, err = _cli(
        capsys,
        "sweep",
        _sweep_file(tmp_path),
        "--out",
        out,
        "--workers",
        "1",
        "--no-progress",
        "--no-plots",
    )
    assert _one_line_error(code, err) and "runs.parquet" in err
    assert (out / "runs.parquet").read_text() == "mine\n"


# ----------------------------------------------------------------------- failures leave nothing
def test_a_failed_command_leaves_no_parent_folders(tmp_path, scn, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nK = [20.0, -1.0]\n")
    code, err = _cli(capsys, "run", bad, "--out", "deep/a/b/out")
    assert _one_line_error(code, err)
    assert not (tmp_path / "deep").exists()

    import adaptarm.commands._outputs as outputs

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outputs, "write_csv", boom)  # fails while writing
    code, err = _cli(capsys, "run", scn, "--out", "deep/a/b/out", "--no-plots")
    assert _one_line_error(code, err) and not (tmp_path / "deep").exists()

    import adaptarm.sweep as sweep_mod
    from adaptarm.errors import SimulationError

    def broken(*a, **k):
        raise SimulationError("the model cannot be built")

    monkeypatch.setattr(sweep_mod, "_schema", broken)  # fails before the first chunk
    code, err = _cli(
        capsys,
        "sweep",
        _sweep_file(tmp_path),
        "--out",
        "deep/a/b/out",
        "--workers",
        "1",
        "--no-progress",
        "--no-plots",
    )
    assert _one_line_error(code, err) and not (tmp_path / "deep").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "s.toml", "scn.toml"]


# ----------------------------------------------------------------------- permissions
@pytest.mark.parametrize("umask, fmode, dmode", [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)])
def test_outputs_get_the_users_permissions(tmp_path, scn, capsys, umask, fmode, dmode):
    old = os.umask(umask)
    try:
        assert _cli(capsys, "run", scn, "--out", tmp_path / "r", "--no-plots")[0] == 0
        assert (
            _cli(
                capsys,
                "sweep",
                _sweep_file(tmp_path),
                "--out",
                tmp_path / "sw",
                "--workers",
                "1",
                "--no-progress",
            )[0]
            == 0
        )
    finally:
        os.umask(old)
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    r, sw = tmp_path / "r", tmp_path / "sw"
    assert mode(r) == dmode and mode(sw) == dmode
    for f in ("metrics.json", "timeseries.csv", "scenario.json", "run.json", ".adaptarm-output"):
        assert mode(r / f) == fmode, f
    for f in (
        "runs.parquet",
        "summary.json",
        "sweep.json",
        ".adaptarm-output",
        "plots/distributions.png",
    ):
        assert mode(sw / f) == fmode, f
    assert mode(sw / "chunks") == dmode and mode(sw / "plots") == dmode
    assert all(mode(c) == fmode for c in (sw / "chunks").iterdir())


# ----------------------------------------------------------------------- sweep processes
def _children(pid: int) -> set[int]:
    kids = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            status = (d / "status").read_text()
        except OSError:
            continue
        fields = dict(line.split(":\t", 1) for line in status.splitlines() if ":\t" in line)
        if fields.get("PPid", "").strip() == str(pid):
            kids.add(int(d.name))
    return kids


def _running(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status  # a zombie has ended


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
def test_kill_9_of_a_sweep_ends_its_workers_and_frees_its_folder(tmp_path, capsys):
    sweep = _sweep_file(tmp_path, runs=800, chunk=5, duration=100.0)  # ~0.1 s a run
    out = tmp_path / "sw"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    cmd = [
        sys.executable,
        "-m",
        "adaptarm",
        "sweep",
        str(sweep),
        "--out",
        str(out),
        "--no-plots",
        "--no-progress",
        "--workers",
    ]
    chunks = lambda: len(list((out / "chunks").glob("runs-*.parquet")))  # noqa: E731

    def wait_for_chunks(proc, n):
        deadline = time.time() + 120
        while time.time() < deadline and chunks() < n:
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)

    proc = subprocess.Popen(cmd + ["2"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    problems = []
    try:
        wait_for_chunks(proc, 1)
        workers = _children(proc.pid)
        assert len(workers) >= 2
        try:  # a second sweep on the same folder while the first runs: refused at once
            second = subprocess.run(
                cmd + ["1", "--resume"], env=env, capture_output=True, text=True, timeout=60
            )
            if not (
                _one_line_error(second.returncode, second.stderr)
                and "another adaptarm command" in second.stderr
            ):
                problems.append(f"a second sweep was not refused ({second.stderr!r})")
        except subprocess.TimeoutExpired:
            problems.append("a second sweep on the same folder ran alongside the first")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    deadline = time.time() + 5
    while time.time() < deadline and any(_running(p) for p in workers):
        time.sleep(0.05)
    alive = [p for p in workers if _running(p)]
    for p in alive:  # do not leave them behind whatever the outcome
        os.kill(p, signal.SIGKILL)
    if alive:
        problems.append(f"workers {alive} outlived their parent by 5 s")
    assert not problems
    # the kernel released the dead sweep's lock: --resume is not blocked, the chunks are there
    from adaptarm.io import output_folder
    from adaptarm.sweep import load_sweep

    with output_folder(
        out, "sweep", fingerprint=load_sweep(sweep).fingerprint(), resume=True
    ) as folder:
        names = [p.name for p in (out / "chunks").iterdir()]  # leftovers of the kill removed
        assert names and all(folder.has(f"chunks/{name}") for name in names)


def test_files_added_to_an_earlier_output_keep_it_adaptarms(tmp_path, scn, capsys):
    from adaptarm.io import OutputError, add_to_output

    out = tmp_path / "o"
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0
    with add_to_output(out) as folder:
        folder.write_with("animation/arm.gif", lambda p: Path(p).write_bytes(b"GIF89a"))
        with pytest.raises(OutputError, match="appeared"):  # never over a file it did not write
            (out / "user.txt").write_text("mine")
            folder.write_with("user.txt", lambda p: Path(p).write_text("adaptarm"))
    assert (out / "user.txt").read_text() == "mine"
    (out / "user.txt").unlink()
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0  # still replaceable
    assert not (out / "animation").exists()
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "a.txt").write_text("x")
    for bad in (victim, tmp_path / "none"):
        with pytest.raises(OutputError):
            with add_to_output(bad):
                pass
    assert _tree(victim) == {"a.txt": b"x"} and not (tmp_path / "none").exists()
    with add_to_output(out):  # while another command adds files there, a run does not replace it
        before = _tree(out)
        code, err = _cli(capsys, "run", scn, "--out", out, "--no-plots")
        assert _one_line_error(code, err) and "another adaptarm command" in err
        assert _tree(out) == before
        # a file that command has written and not yet recorded: still its, not a foreign one
        (out / "written-not-recorded.csv").write_text("t\n")
        code, err = _cli(capsys, "run", scn, "--out", out, "--no-plots")
        assert _one_line_error(code, err) and "another adaptarm command" in err
        (out / "written-not-recorded.csv").unlink()


def test_a_killed_runs_staging_folder_is_cleared_by_the_next_run(tmp_path, scn, capsys):
    import fcntl

    stale = tmp_path / ".adaptarm-tmp-o-killed"  # a run killed while writing: lock not held
    stale.mkdir()
    (stale / ".adaptarm-lock").write_text("12345\n")
    (stale / "metrics.json").write_text("{}")
    busy = tmp_path / ".adaptarm-tmp-o-running"  # a run still writing: its lock is held
    busy.mkdir()
    fd = os.open(busy / ".adaptarm-lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    aside = tmp_path / ".adaptarm-tmp-o-old-x"  # an earlier output moved aside: no lock
    (aside / "prev").mkdir(parents=True)
    mine = tmp_path / ".adaptarm-tmp-o-notes"  # the user's, with a file named like a lock
    mine.mkdir()
    (mine / ".adaptarm-lock").write_text("")
    (mine / "thesis.txt").write_text("chapter 1")
    try:
        assert _cli(capsys, "run", scn, "--out", tmp_path / "o", "--no-plots")[0] == 0
    finally:
        os.close(fd)
    assert not stale.exists() and busy.exists() and (aside / "prev").exists()
    assert (mine / "thesis.txt").read_text() == "chapter 1"
    assert not [
        p
        for p in tmp_path.iterdir()
        if p.name.startswith(".adaptarm-tmp-o-") and p not in (busy, aside, mine)
    ]


def test_an_animation_added_to_a_run_keeps_it_adaptarms(tmp_path, scn, capsys):
    pytest.importorskip("PIL")
    out = tmp_path / "o"
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0
    code, err = _cli(capsys, "animate", out, "--speed", "4")
    assert code == 0, err
    manifest = (out / ".adaptarm-output").read_text()
    listed = {json.loads(x).get("file") for x in manifest.splitlines()}
    assert {"animation.gif", "report.html"} <= listed
    assert b"image/gif" in (out / "report.html").read_bytes()  # embedded in the report
    assert not [p for p in out.iterdir() if p.name.startswith(".adaptarm-tmp-")]
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0  # still replaceable


# ----------------------------------------------------------------------- temporary names
def test_only_temporary_names_adaptarm_recorded_are_removed(tmp_path, scn, capsys):
    from adaptarm.io import add_to_output

    out = tmp_path / "o1"
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0
    (out / ".adaptarm-tmp-notes").mkdir()  # named like adaptarm's, made by the user
    (out / ".adaptarm-tmp-notes" / "thesis.txt").write_text("chapter 1")
    before = _tree(out)
    code, err = _cli(capsys, "run", scn, "--out", out, "--no-plots")
    assert _one_line_error(code, err) and ".adaptarm-tmp-notes" in err
    assert _tree(out) == before
    with pytest.raises(Exception, match="adaptarm-tmp-notes"):
        with add_to_output(out):
            pass
    assert _tree(out) == before
    (out / ".adaptarm-tmp-notes" / "thesis.txt").unlink()
    (out / ".adaptarm-tmp-notes").rmdir()

    # a write cut short leaves a temporary name it recorded first: adaptarm's, removed later
    with pytest.raises(KeyboardInterrupt):
        with add_to_output(out) as folder:
            folder.temp_path("animation.gif").write_bytes(b"GIF89a")
            raise KeyboardInterrupt
    assert [p.name for p in out.iterdir() if p.name.startswith(".adaptarm-tmp-")]
    assert _cli(capsys, "run", scn, "--out", out, "--no-plots")[0] == 0
    assert not [p for p in out.iterdir() if p.name.startswith(".adaptarm-tmp-")]

    sweep = _sweep_file(tmp_path)
    sw = tmp_path / "sw"
    args = ["--workers", "1", "--no-progress", "--no-plots"]
    assert _cli(capsys, "sweep", sweep, "--out", sw, *args)[0] == 0
    (sw / "chunks" / ".adaptarm-tmp-notes.txt").write_text("mine")  # at any depth
    before = _tree(sw)
    code, err = _cli(capsys, "sweep", sweep, "--out", sw, "--resume", *args)
    assert _one_line_error(code, err) and "chunks/.adaptarm-tmp-notes.txt" in err
    assert _tree(sw) == before


def test_a_parent_that_cannot_be_made_is_one_line(tmp_path, scn, capsys, monkeypatch):
    if Path("/proc/self").is_dir():
        code, err = _cli(capsys, "run", scn, "--out", "/proc/nope/out", "--no-plots")
        assert _one_line_error(code, err) and "/proc/nope/out" in err
    real = os.mkdir

    def full(path, *a, **k):  # the disk fills between the check and the writing
        if Path(path) == tmp_path / "deep" / "a":
            raise OSError(28, "No space left on device", str(path))
        return real(path, *a, **k)

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(os, "mkdir", full)
    code, err = _cli(capsys, "run", scn, "--out", "deep/a/out", "--no-plots")
    assert _one_line_error(code, err) and "No space left" in err and "deep/a/out" in err
    assert not (tmp_path / "deep").exists()


def test_an_animation_into_another_runs_folder_is_recorded_there(tmp_path, scn, capsys):
    pytest.importorskip("PIL")
    c1, c2 = tmp_path / "c1", tmp_path / "c2"
    for c in (c1, c2):
        assert _cli(capsys, "run", scn, "--out", c, "--no-plots")[0] == 0
    report = (c1 / "report.html").read_bytes()
    for _ in range(2):  # the second replaces the animation adaptarm recorded
        code, err = _cli(capsys, "animate", c2, "--speed", "4", "--out", c1 / "animation.gif")
        assert code == 0, err
    listed = {json.loads(x).get("file") for x in (c1 / ".adaptarm-output").read_text().splitlines()}
    assert "animation.gif" in listed
    assert (c1 / "report.html").read_bytes() == report  # c1's report does not show c2's motion
    assert not [p for p in c1.iterdir() if p.name.startswith(".adaptarm-tmp-")]
    (c1 / "notes.gif").write_bytes(b"mine")  # a file adaptarm did not write is never replaced
    code, err = _cli(capsys, "animate", c2, "--speed", "4", "--out", c1 / "notes.gif")
    assert _one_line_error(code, err) and "notes.gif" in err
    assert (c1 / "notes.gif").read_bytes() == b"mine"
    (c1 / "notes.gif").unlink()
    assert _cli(capsys, "run", scn, "--out", c1, "--no-plots")[0] == 0  # still replaceable


def test_csv_is_what_savetxt_writes(tmp_path):
    """The time series' CSV, written a block of rows per formatting, is byte for byte what
    numpy.savetxt writes with the same format (NaN, infinities, -0, tiny and huge numbers, a
    block boundary inside the table, and a single column)."""
    import io as _io

    import numpy as np

    from adaptarm.io import write_csv

    rng = np.random.default_rng(4)
    table = rng.normal(size=(1300, 7)) * np.logspace(-300, 300, 7)
    table[3, 1], table[600, 2], table[700, 3], table[1299, 6] = np.nan, np.inf, -np.inf, -0.0
    for t in (table, table[:, :1], table[:0]):
        header = [f"c{i}" for i in range(t.shape[1])]
        write_csv(tmp_path / "t.csv", header, t)
        want = _io.StringIO()
        np.savetxt(want, t, delimiter=",", header=",".join(header), comments="", fmt="%.10g")
        assert (tmp_path / "t.csv").read_text() == want.getvalue()


def test_metrics_are_json_safe_whatever_numbers_they_hold():
    """metrics.json's values (simulation.summary.clean): NaN and infinities become null, NumPy
    scalars and arrays (0-d, 1-d, 2-d) plain numbers and lists, tuples lists, the rest as is."""
    import math

    import numpy as np

    from adaptarm.simulation.summary import clean

    got = clean(
        {
            "a": [1.0, math.nan, -math.inf, 2],
            "b": np.array([[0.5, np.nan], [np.inf, -0.0]]),
            "c": (np.float64(3.0), np.float32(np.nan), np.int64(7), True, None, "not excited"),
            "d": {"e": np.array(4.0), "f": np.array([], float), "g": -0.0},
            "h": math.inf,
        }
    )
    assert got == {
        "a": [1.0, None, None, 2],
        "b": [[0.5, None], [None, -0.0]],
        "c": [3.0, None, 7, True, None, "not excited"],
        "d": {"e": 4.0, "f": [], "g": -0.0},
        "h": None,
    }
    assert type(got["c"][0]) is float and type(got["c"][2]) is int and got["c"][3] is True
    assert math.copysign(1.0, got["b"][1][1]) == -1.0
    json_text = __import__("json").dumps(got, allow_nan=False)  # strict JSON
    assert "NaN" not in json_text and "Infinity" not in json_text


def test_recent_values_drop_the_one_used_longest_ago_past_the_limit():
    from adaptarm._recent import Recent

    kept = Recent(10, size=len)
    kept.put("a", "xxxx")
    kept.put("b", "xxxx")
    assert kept.get("a") == "xxxx"  # now used more recently than "b"
    kept.put("c", "xxxx")  # 12 > 10: "b" goes
    assert kept.get("b") is None and kept.get("a") and kept.get("c") and len(kept) == 2
    kept.put("a", "x" * 11)  # larger than the limit alone: not kept, nor anything else
    assert kept.get("a") is None and len(kept) == 0
