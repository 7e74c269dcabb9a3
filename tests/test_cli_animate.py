"""``adaptarm animate``: its help says which report.html it rewrites, and --out elsewhere
rewrites none."""

import json
from pathlib import Path

import pytest

from adaptarm.cli import main
from test_cli_set import PAPER, ROOT, _run_cli  # noqa: F401  (the command-line helpers)


@pytest.fixture()
def runs(tmp_path, capsys):
    """Two adaptarm run folders of a short paper run (each with its report.html)."""
    out = []
    for name in ("a", "b"):
        folder = tmp_path / name
        code, _, err = _run_cli(
            capsys, "run", PAPER, "--set", "simulation.duration=0.4", "--no-plots", "--out", folder
        )
        assert code == 0, err
        out.append(folder)
    return out


def _manifest(folder: Path) -> str:
    return (folder / ".adaptarm-output").read_text()


def test_help_says_which_report_is_rewritten(capsys):
    with pytest.raises(SystemExit) as info:
        main(["animate", "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert (
        "Without --out (or with --out RUN_DIR/animation.gif) it writes RUN_DIR/animation.gif "
        "and embeds it in RUN_DIR/report.html"
    ) in text
    assert "That is the only case in which a report.html is rewritten" in text
    assert "any other FILE leaves every report.html unchanged" in text


def test_out_elsewhere_rewrites_no_report(runs, tmp_path, capsys):
    a, b = runs
    report_a, report_b = (a / "report.html").read_bytes(), (b / "report.html").read_bytes()
    # another name in the run's own folder: written and recorded, the report left alone
    code, out, err = _run_cli(capsys, "animate", a, "--out", a / "other.gif")
    assert code == 0, err
    assert (a / "other.gif").read_bytes().startswith(b"GIF8") and "other.gif" in _manifest(a)
    assert (a / "report.html").read_bytes() == report_a
    assert f"{a / 'report.html'} is unchanged (it embeds only {a / 'animation.gif'}" in out
    # another adaptarm folder's animation.gif: recorded there, neither report rewritten
    code, out, err = _run_cli(capsys, "animate", a, "--out", b / "animation.gif")
    assert code == 0, err
    assert "animation.gif" in _manifest(b)
    assert (b / "report.html").read_bytes() == report_b
    assert (a / "report.html").read_bytes() == report_a
    assert "embedded" not in out
    # a plain folder
    code, out, err = _run_cli(capsys, "animate", a, "--out", tmp_path / "plain.gif")
    assert code == 0, err
    assert (tmp_path / "plain.gif").exists() and (a / "report.html").read_bytes() == report_a
    # the default: the run's own report embeds it
    code, out, err = _run_cli(capsys, "animate", a)
    assert code == 0, err
    text = (a / "report.html").read_text()
    assert 'id="animation"' in text and f"embedded it in {a / 'report.html'}" in out
    assert 'id="animation"' not in (b / "report.html").read_text()
    assert json.loads((a / "run.json").read_text())["set"] == [
        {"key": "simulation.duration", "value": 0.4}
    ]
