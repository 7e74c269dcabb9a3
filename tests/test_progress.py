"""Progress of single runs: the Python loops report simulated time to a hook; the command line
shows a bar on a terminal only, and never with --quiet."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm import cli
from adaptarm.commands import _progress
from adaptarm.simulation.progress import current, reporting

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


class Recorder:
    def __init__(self):
        self.starts, self.times = [], []

    def start(self, duration):
        self.starts.append(duration)

    def update(self, t):
        self.times.append(t)


def _short(tmp_path, extra=""):
    toml = tmp_path / "short.toml"
    text = (EXAMPLES / "paper.toml").read_text().replace("duration = 5.0", "duration = 0.3" + extra)
    if "sampled" in extra:  # the continuous solver's tolerance does not apply
        text = text.replace("rtol = 1e-8", "")
    toml.write_text(text)
    return toml


@pytest.mark.parametrize("extra", ["", '\nmode = "sampled"\nengine = "python"\nrate_hz = 1000.0'])
def test_python_loops_report_simulated_time(tmp_path, extra):
    rec = Recorder()
    with reporting(rec):
        res = adaptarm.simulate(_short(tmp_path, extra))
    assert current() is None
    assert rec.starts == [pytest.approx(0.3)]
    t = np.array(rec.times)
    assert t.size >= 10 and t.min() >= 0.0 and t.max() == pytest.approx(0.3, abs=0.01)
    # the run reported is the run made: same numbers as without a hook
    np.testing.assert_array_equal(res.q, adaptarm.simulate(_short(tmp_path, extra)).q)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal_only(tmp_path, monkeypatch):
    monkeypatch.setattr(_progress, "DELAY", 0.0)
    toml = _short(tmp_path)
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert cli.main(["run", str(toml), "--out", str(tmp_path / "a"), "--no-plots"]) == 0
    shown = term.getvalue()
    assert "simulating" in shown and "t = " in shown and "s/s" in shown  # time, rate
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert cli.main(["run", str(toml), "--out", str(tmp_path / "b"), "--no-plots", "--quiet"]) == 0
    assert term.getvalue() == ""
    pipe = io.StringIO()  # not a terminal
    monkeypatch.setattr(sys, "stderr", pipe)
    assert cli.main(["run", str(toml), "--out", str(tmp_path / "c"), "--no-plots"]) == 0
    assert pipe.getvalue() == ""


def test_bar_waits_before_showing(tmp_path, monkeypatch):
    """A run shorter than DELAY prints nothing even on a terminal."""
    monkeypatch.setattr(_progress, "DELAY", 60.0)
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert cli.main(["run", str(_short(tmp_path)), "--out", str(tmp_path / "a"), "--no-plots"]) == 0
    assert term.getvalue() == ""


@pytest.mark.parametrize("command", ["run", "paper", "sweep", "compare"])
def test_every_command_takes_both_spellings_of_no_bar(command):
    """``--quiet`` and ``--no-progress`` mean the same on each command that shows a bar (run and
    paper said one, sweep and compare the other)."""
    parser = cli.build_parser()
    need = [] if command == "paper" else ["x.toml"]
    need += ["--out", "o"]
    dest = "no_progress" if command in ("sweep", "compare") else "quiet"
    for flag in ("--quiet", "--no-progress"):
        assert getattr(parser.parse_args([command, *need, flag]), dest) is True
    assert getattr(parser.parse_args([command, *need]), dest) is False
