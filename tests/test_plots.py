"""The figures: one style (units on every axis, events marked from the run's own data, torque-
limit hits shaded), series thinned for drawing without losing their envelope, each row's
distance to its target, and the figure formats of the command line and report.html."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm import plots, style
from adaptarm.cli import FIGURE_FORMATS, main
from adaptarm.scenario import read_toml

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _payload_run(duration=4.0):
    raw = read_toml(EXAMPLES / "payload.toml")
    raw["simulation"].update(duration=duration, output_dt=0.01)
    return adaptarm.simulate(raw)


@pytest.fixture(scope="module")
def payload_run():
    return _payload_run()


def _time_figures(res, tau_limit=None):
    kw = {"tau_limit": tau_limit}
    return {
        "position": plots.position_figure(res, **kw),
        "velocity": plots.velocity_figure(res, **kw),
        "torque": plots.torque_figure(res, **kw),
        "error": plots.error_figure(res, **kw),
        "parameters": plots.parameter_figure(res, **kw),
        "parameter_distance": plots.parameter_distance_figure(res, **kw),
        "lyapunov": plots.lyapunov_figure({"adaptive": res}, **kw),
    }


_UNIT = re.compile(r"\[[^\]]+\]$")


def test_every_axis_of_every_run_figure_says_its_unit(payload_run):
    for name, fig in _time_figures(payload_run).items():
        for ax in fig.axes:
            if not ax.get_visible():
                continue
            assert _UNIT.search(ax.get_ylabel()), (name, ax.get_ylabel())
            if ax.get_xlabel():
                assert ax.get_xlabel() == "t [s]", (name, ax.get_xlabel())
        assert any(ax.get_xlabel() == "t [s]" for ax in fig.axes), name
    ylabels = {ax.get_ylabel() for ax in _time_figures(payload_run)["parameters"].axes}
    assert ylabels == {
        "P1 [kg m²]",
        "P2 [kg m²]",
        "P3 [kg m²]",
        "P4 [N m]",
        "P5 [N m]",
        "P6 [kg m²]",
        "P7 [kg m²]",
        "P8 [N m]",
    }
    assert _time_figures(payload_run)["lyapunov"].axes[0].get_ylabel() == "V [J]"


def test_parameter_units_where_they_are_known():
    assert style.parameter_unit("P4", "two-link-paper") == "N m"
    assert style.parameter_unit("P7", "two-link-paper") == "kg m²"
    assert style.parameter_unit("P4", "planar-3link") == ""  # not the paper's arm: not known
    assert style.parameter_unit("shoulder_lift_joint|wrist_1_joint.mx", None) == "kg m"
    assert style.parameter_unit("elbow_joint|elbow_joint.Izz+", None) == "kg m²"
    assert style.parameter_unit("viscous_3", None) == "N m s/rad"
    assert style.parameter_unit("p1_2", None) == ""


def _vlines_at(ax, t):
    return [
        ln
        for ln in ax.get_lines()
        if len(ln.get_xdata()) == 2
        and np.all(np.asarray(ln.get_xdata()) == t)
        and ln.get_xdata()[0] == ln.get_xdata()[1]
    ]


def test_every_time_plot_marks_the_payload_change(payload_run):
    at = payload_run.parameter_change_at
    assert at == 3.0
    for name, fig in _time_figures(payload_run).items():
        axes = [ax for ax in fig.axes if ax.get_visible()]
        for ax in axes:
            assert _vlines_at(ax, at), (name, "no mark at the change")
        labels = [ln.get_label() for ln in axes[0].get_lines()]
        assert any("payload" in lb for lb in labels), (name, labels)


def test_without_a_change_no_payload_mark_but_the_rest_of_the_motion(payload_run):
    raw = read_toml(EXAMPLES / "waypoints.toml")
    raw["simulation"].update(duration=4.0, output_dt=0.01)
    res = adaptarm.simulate(raw)
    events = style.run_events(res)
    # three moves of 1 s with dwells of 0.5 s: rests begin at 1, 2.5 and 4 s
    assert [(e.kind, e.t) for e in events] == [("rest", 1.0), ("rest", 2.5), ("rest", 4.0)]
    fig = plots.position_figure(res)
    assert not [ln for ln in fig.axes[0].get_lines() if "payload" in ln.get_label()]
    for t in (1.0, 2.5, 4.0):
        assert all(_vlines_at(ax, t) for ax in fig.axes)


def test_a_ramp_of_A_is_an_event_with_its_duration():
    raw = read_toml(EXAMPLES / "paper.toml")
    raw["simulation"].update(duration=2.0, output_dt=0.01)
    raw["plant"]["input_scaling_change"] = {
        "kind": "ramp",
        "at": 0.5,
        "to": [0.3, 0.3],
        "duration": 1.0,
    }
    res = adaptarm.simulate(raw)
    ev = [e for e in style.run_events(res) if e.kind == "scaling"]
    assert [(e.t, e.duration) for e in ev] == [(0.5, 1.0)]
    fig = plots.torque_figure(res)
    ax = fig.axes[0]
    assert _vlines_at(ax, 0.5) and any("A ramps" in ln.get_label() for ln in ax.get_lines())
    band = [p for p in ax.patches if np.isclose(p.get_x(), 0.5) and np.isclose(p.get_width(), 1.0)]
    assert band  # the ramp's span


def test_torque_limit_hits_are_shaded_on_the_joint_that_hits():
    raw = read_toml(EXAMPLES / "paper.toml")
    raw["simulation"].update(duration=1.0, output_dt=0.005)
    raw["plant"]["torque_limit"] = [1000.0, 2.0]  # joint 2 saturates in the move, joint 1 not
    res = adaptarm.simulate(raw)
    assert style.torque_limit(res).tolist() == [1000.0, 2.0]
    spans = style.limit_spans(res.t, res.tau, style.torque_limit(res))
    assert spans[0] == [] and spans[1]
    hit = np.abs(res.tau[:, 1]) >= 2.0 * (1 - 1e-9)
    a, b = spans[1][0]
    assert a == res.t[np.argmax(hit)]
    fig = plots.torque_figure(res)
    shaded = [
        [p for p in ax.patches if p.get_label() == "torque limit hit" or np.isclose(p.get_x(), a)]
        for ax in fig.axes
    ]
    assert not shaded[0] and shaded[1]
    fig = plots.error_figure(res)  # one axes for every joint: every joint's hits
    assert any(np.isclose(p.get_x(), a) for p in fig.axes[0].patches)
    for name, fig in _time_figures(res).items():  # every time plot shows them
        if name in ("position", "velocity", "torque"):
            continue  # per joint, as above
        axes = [ax for ax in fig.axes if ax.get_visible()]
        assert all(any(np.isclose(p.get_x(), a) for p in ax.patches) for ax in axes), name


def test_thin_keeps_every_columns_extremes():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 100_001)
    y = np.sin(40 * t) + 0.1 * rng.standard_normal(t.size)
    y[5000:5010] = np.nan
    tt, yy = style.thin(t, y, 700)
    assert tt.size <= 2 * 700 + 2 and np.all(np.diff(tt) > 0)
    assert tt[0] == t[0] and tt[-1] == t[-1]
    assert np.nanmax(yy) == np.nanmax(y) and np.nanmin(yy) == np.nanmin(y)
    # each run of samples keeps its own extremes: the envelope drawn is the envelope sampled
    size = -(-t.size // 700)
    for k in (0, 17, 350, 699):
        run = slice(k * size, min((k + 1) * size, t.size))
        sel = (tt >= t[run][0]) & (tt <= t[run][-1])
        assert np.nanmax(yy[sel]) == np.nanmax(y[run]) and np.nanmin(yy[sel]) == np.nanmin(y[run])
    short_t, short_y = style.thin(t[:1000], y[:1000], 700)
    assert short_t.size == 1000  # short enough: as it is


def test_figures_are_drawn_from_thinned_series():
    raw = read_toml(EXAMPLES / "paper.toml")
    raw["simulation"].update(duration=1.0, output_dt=5e-5)  # 20,001 samples
    res = adaptarm.simulate(raw)
    fig = plots.position_figure(res)
    ax = fig.axes[0]
    cols = style.columns_of(ax)
    assert res.t.size > 4 * cols
    drawn = [ln for ln in ax.get_lines() if ln.get_label() in ("joint 1", "desired")]
    assert len(drawn) == 2
    for ln in drawn:
        assert len(ln.get_xdata()) <= 2 * cols + 2
        assert np.max(ln.get_ydata()) == np.max(
            res.q[:, 0] if ln.get_label() == "joint 1" else res.q_d[:, 0]
        )


def test_parameter_distance_restarts_at_the_change(payload_run):
    res = payload_run
    dist, rows = plots.parameter_distance(res)
    assert rows == [0, 1]
    target = res.target_parameters_at(res.t)
    k = int(np.searchsorted(res.t, 3.5))
    want = np.linalg.norm(res.P_hat[k, 5:] - target[k, 5:]) / np.linalg.norm(target[k, 5:])
    assert dist[k, 1] == pytest.approx(want, rel=1e-12)
    fig = plots.parameter_distance_figure(res)
    ax = fig.axes[0]
    rows_drawn = [ln for ln in ax.get_lines() if ln.get_label().startswith("row ")]
    assert len(rows_drawn) == 2
    for ln in rows_drawn:  # no segment joins the distance to the old and to the new target
        x, y = np.asarray(ln.get_xdata()), np.asarray(ln.get_ydata())
        gap = np.flatnonzero(np.isnan(y))
        assert gap.size == 1 and x[gap[0]] == res.parameter_change_at


@pytest.mark.slow
def test_parameter_distance_figure_of_a_urdf_robot(tmp_path):
    """UR5 (136 parameters) with a payload: one line per joint row, each the row's normalised
    distance to its piecewise target; run figures name it parameters.png."""
    pytest.importorskip("pinocchio")
    raw = read_toml(EXAMPLES / "ur5.toml")
    raw["plant"]["engine"] = "pinocchio"
    for key in ("viscous", "armature"):
        raw["plant"].pop(key, None)
    raw["controller"]["friction"] = False
    raw["plant"]["payload"] = {"at": 0.2, "mass": 2.0, "com": [0.0, 0.0, 0.1]}
    raw["simulation"].update(duration=0.4, output_dt=0.01, rtol=1e-5, atol=1e-7)
    res = adaptarm.simulate(raw)
    assert res.n_parameters > plots.MAX_PANELS
    fig = plots.parameter_figure(res)
    ax = fig.axes[0]
    lines = [ln for ln in ax.get_lines() if ln.get_label().startswith("row ")]
    assert len(lines) == res.dof == 6
    assert (
        sum(int(re.search(r"\((\d+) parameters\)", ln.get_label()).group(1)) for ln in lines)
        == res.n_parameters
    )
    dist, _ = plots.parameter_distance(res)
    k = int(np.searchsorted(res.t, 0.3))
    y = np.asarray(lines[2].get_ydata())
    x = np.asarray(lines[2].get_xdata())
    assert y[np.searchsorted(x, res.t[k])] == pytest.approx(dist[k, 2], rel=1e-12)
    assert "[1]" in ax.get_ylabel() and _vlines_at(ax, 0.2)
    names = plots.run_figures(res, tmp_path)
    assert "parameters.png" in names and "parameter_distance.png" not in names


def test_a_runs_parameter_figure_is_handed_out_first_and_the_names_keep_their_order(tmp_path):
    """The run's longest figure (a panel per parameter) goes to the workers first, so that
    they end together; the files come back in the figures' own order, the same files as drawn
    one after the other."""
    from adaptarm.figure_pool import FigurePool, Job

    raw = read_toml(EXAMPLES / "paper.toml")
    raw["simulation"]["duration"] = 0.5
    res = adaptarm.simulate(raw)
    handed = []

    class Recording:
        def submit(self, fn, key, data, path, fmt, **kw):
            handed.append(key)
            return Job(value=fn(key, data, path, fmt, **kw))

    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
    names = plots.run_figures(res, tmp_path / "a", pool=Recording())
    assert handed[0] == "parameters" and sorted(handed) == sorted(set(handed))
    with FigurePool(enabled=False) as alone:
        alone_names = plots.run_figures(res, tmp_path / "b", pool=alone)
    assert [Path(n).name for n in alone_names] == [Path(n).name for n in names]
    assert [Path(n).stem for n in names][:5] == [
        "position",
        "velocity",
        "torque",
        "error",
        "parameters",
    ]


def test_format_option_is_the_style_modules_formats():
    assert FIGURE_FORMATS == style.FORMATS


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_run_writes_figures_in_the_format_asked_and_the_report_shows_them(tmp_path, capsys, fmt):
    scn = tmp_path / "s.toml"
    scn.write_text(
        (EXAMPLES / "paper.toml").read_text().replace("duration = 5.0", "duration = 1.0")
    )
    out = tmp_path / "out"
    assert main(["run", str(scn), "--out", str(out), "--format", fmt]) == 0, capsys.readouterr().err
    figs = sorted(p.name for p in out.glob(f"*.{fmt}"))
    assert {"position", "velocity", "torque", "error", "parameters", "lyapunov"} <= {
        Path(f).stem for f in figs
    }
    head = (out / figs[0]).read_bytes()[:200]
    assert (b"<svg" in head) if fmt == "svg" else head.startswith(b"%PDF")
    html = (out / "report.html").read_text()
    if fmt == "svg":
        assert not list(out.glob("*.png"))  # the report embeds the SVGs themselves
        assert html.count('src="data:image/svg+xml;base64,') == len(figs)
    else:  # a PNG beside each PDF, for the report
        assert sorted(p.stem for p in out.glob("*.png")) == [Path(f).stem for f in figs]
        assert html.count('src="data:image/png;base64,') == len(figs)


def test_a_format_that_is_not_known_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["paper", "--out", str(tmp_path / "p"), "--format", "jpg"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'jpg'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p").exists()
    with pytest.raises(ValueError, match="figure format must be one of png, svg, pdf"):
        style.check_format("eps")


def test_figure_workers_write_the_same_files_as_one_process(tmp_path, monkeypatch, capsys):
    """``adaptarm paper`` draws its figures and animation in worker processes where it can;
    with ADAPTARM_FIGURE_WORKERS=1 in the command's own process: the same bytes either way."""
    from adaptarm.figure_pool import default_workers

    outs = {}
    for workers in ("1", "2"):
        monkeypatch.setenv("ADAPTARM_FIGURE_WORKERS", workers)
        assert default_workers() == int(workers)
        out = tmp_path / f"w{workers}"
        assert main(["paper", "--out", str(out), "--duration", "1.2", "--quiet"]) == 0
        outs[workers] = {
            p.name: p.read_bytes() for p in out.iterdir() if p.suffix in (".png", ".gif")
        }
    assert len(outs["1"]) == 12 and "animation.gif" in outs["1"]
    assert outs["1"] == outs["2"]
    monkeypatch.setenv("ADAPTARM_FIGURE_WORKERS", "many")
    assert main(["paper", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "ADAPTARM_FIGURE_WORKERS must be a positive integer" in err
    assert not (tmp_path / "bad").exists()


def test_a_failing_figure_job_is_raised_after_every_job_ended(tmp_path):
    from adaptarm.errors import AdaptarmError
    from adaptarm.figure_pool import FigurePool, wait_all

    with FigurePool(workers=2) as pool:
        jobs = [
            pool.submit(_write_after, tmp_path / "a", 0.3),
            pool.submit(_fail),
            pool.submit(_write_after, tmp_path / "b", 0.0),
        ]
        with pytest.raises(AdaptarmError, match="no such figure"):
            wait_all(jobs)
        assert (tmp_path / "a").exists() and (tmp_path / "b").exists()


def test_figure_workers_are_forked_from_the_first_once_it_has_loaded_matplotlib():
    """Matplotlib is imported once: the further workers are forked from the first worker."""
    from adaptarm.figure_pool import FigurePool, wait_all

    with FigurePool(workers=2) as pool:
        infos = wait_all([pool.submit(_worker_info, 0.5) for _ in range(2)])
    pids = {pid for pid, _, _ in infos}
    assert len(pids) == 2 and os.getpid() not in pids
    assert any(parent in pids for _, parent, _ in infos)  # one worker forked the other
    assert all(loaded for _, _, loaded in infos)


def test_a_worker_that_ends_fails_its_job_and_the_others_still_run(tmp_path):
    from adaptarm.errors import AdaptarmError
    from adaptarm.figure_pool import FigurePool, wait_all

    with FigurePool(workers=2) as pool:
        jobs = [pool.submit(os._exit, 3)]
        jobs += [pool.submit(_write_after, tmp_path / f"{k}", 0.05) for k in range(3)]
        with pytest.raises(AdaptarmError, match="ended before it finished"):
            wait_all(jobs)
    assert all((tmp_path / f"{k}").exists() for k in range(3))


def _worker_info(delay):
    import sys
    import time

    time.sleep(delay)
    return os.getpid(), os.getppid(), "matplotlib.figure" in sys.modules


def _write_after(path, delay):
    import time

    time.sleep(delay)
    path.write_text("done")


def _fail():
    from adaptarm.errors import AdaptarmError

    raise AdaptarmError("no such figure")


def test_sweep_writes_its_figures_as_svg(tmp_path, capsys):
    scn = tmp_path / "short.toml"
    scn.write_text(
        (EXAMPLES / "paper.toml").read_text().replace("duration = 5.0", "duration = 1.0")
    )
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        f'base = "{scn}"\nruns = 4\nseed = 3\nchunk_size = 2\n'
        '[set]\n"simulation.mode" = "sampled"\n"simulation.duration" = 0.5\n'
        '[vary]\n"plant.input_scaling" = { uniform = [0.4, 1.2] }\n'
    )
    out = tmp_path / "sw"
    assert (
        main(
            [
                "sweep",
                str(sweep),
                "--out",
                str(out),
                "--workers",
                "1",
                "--no-progress",
                "--format",
                "svg",
            ]
        )
        == 0
    ), capsys.readouterr().err
    assert {p.name for p in (out / "plots").iterdir()} == {
        "final_error_vs_inputs.svg",
        "distributions.svg",
        "worst_runs.svg",
    }
    assert (out / "report.html").read_text().count('src="data:image/svg+xml;base64,') == 3


def test_figure_workers_only_on_idle_cores(monkeypatch):
    import adaptarm.figure_pool as fp

    monkeypatch.delenv("ADAPTARM_FIGURE_WORKERS", raising=False)
    monkeypatch.setattr(fp, "_can_fork", lambda: True)
    monkeypatch.setattr(fp, "_usable_cores", lambda: 2)
    monkeypatch.setattr(fp, "_others_busy", lambda: 0.1)
    assert fp.default_workers() == 2
    monkeypatch.setattr(fp, "_others_busy", lambda: 0.8)  # most of the other core taken
    assert fp.default_workers() == 1
    monkeypatch.setattr(fp, "_usable_cores", lambda: 16)
    assert fp.default_workers() == fp.MAX_WORKERS
    monkeypatch.setattr(fp, "_can_fork", lambda: False)
    assert fp.default_workers() == 1


def test_the_cores_other_work_keeps_busy_are_measured_without_the_caller():
    """As many processes spinning as there are cores are seen as (nearly) every core busy;
    the caller's own work is not counted; and on a machine left alone, right after other
    work ended, the window sees the cores free (not a load average that lags by a minute)."""
    import subprocess
    import sys
    import time

    import adaptarm.figure_pool as fp

    if fp._cpu_times() is None:
        pytest.skip("no /proc/stat")
    cores = os.cpu_count() or 1
    spin = "import time\nend = time.time() + 20\nwhile time.time() < end: pass"
    spinners = [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(cores)]
    try:
        time.sleep(0.3)
        fp.mark()
        busy = fp._others_busy()
    finally:
        for proc in spinners:
            proc.kill()
            proc.wait()
    assert busy > cores - 0.6
    fp.mark()
    time.sleep(0.3)
    before = fp._others_busy()  # the rest of the machine (a parallel test run's other worker)
    fp.mark()
    end = time.process_time() + 0.3
    while time.process_time() < end:  # this process busy: its own core is not "other work"
        pass
    spinning = fp._others_busy()
    fp.mark()
    time.sleep(0.3)
    after = fp._others_busy()
    # its own core is not counted: no more than the rest of the machine does just before and
    # after (its own core counted would add about one). Not against the core count: under
    # contention (a parallel test run's other worker and its processes) the caller gets less
    # than a core, and the others rightly keep more than cores - 1 busy
    assert spinning < max(before, after) + 0.7
    if max(before, after) < 0.3:  # a machine left alone: the spinning caller is seen as nothing
        assert spinning < 0.6


def test_the_commands_own_helper_processes_are_not_other_work():
    """A process this command registered as its helper (the figure pool's first worker does
    so) and the process it started, both spinning: their cores are not the machine's other work
    once registered (the second process of a first compile starts beside a figure worker that
    loads Matplotlib), and are before."""
    import subprocess
    import sys
    import time

    import adaptarm._machine as M

    if M.cpu_times() is None or M._proc_ticks(os.getpid()) is None:
        pytest.skip("no /proc")
    spin = "import time\nend = time.time() + 20\nwhile time.time() < end: pass"
    helper = (
        "import subprocess, sys\n"
        f"child = subprocess.Popen([sys.executable, '-c', {spin!r}])\n"
        f"{spin}\nchild.kill()"
    )
    proc = subprocess.Popen([sys.executable, "-c", helper])
    try:
        deadline = time.monotonic() + 10
        while not M._children(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        M.mark()
        time.sleep(0.4)
        other = M.others_busy()
        M.add_helper(proc.pid)
        assert set(M.helper_ticks()) == {proc.pid, *M._children(proc.pid)}
        assert len(M.helper_ticks()) == 2
        M.mark()
        time.sleep(0.4)
        own = M.others_busy()
    finally:
        M.remove_helper(proc.pid)
        for pid in M._children(proc.pid):
            os.kill(pid, 9)
        proc.kill()
        proc.wait()
    assert not M._HELPERS
    # the two spinners take most of the two cores (a share of them under a parallel test
    # run): counted as other work, then not
    assert other > own + 0.5, (other, own)


def test_compare_writes_pdf_figures_and_its_report_shows_their_pngs(tmp_path, capsys):
    from test_compare import _cli, _suite

    out = tmp_path / "cmp"
    assert _cli(_suite(tmp_path), "--out", out, "--format", "pdf") == 0, capsys.readouterr().err
    pdfs = sorted(p.stem for p in (out / "plots").glob("*.pdf"))
    assert "box_rms_error" in pdfs and "worst_runs" in pdfs
    assert sorted(p.stem for p in (out / "plots").glob("*.png")) == pdfs
    html = (out / "report.html").read_text()
    assert html.count('src="data:image/png;base64,') == len(pdfs)
    assert "plots/box_rms_error.pdf" in (out / "report.md").read_text()
