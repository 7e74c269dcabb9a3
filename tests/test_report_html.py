"""report.html of the paper, run and sweep folders: self-contained, and checked in a real
browser (headless Chromium): no console error, every image and the animation decode, the
metrics table shows the numbers of metrics.json, and a screenshot is not blank.

Chromium is Debian's ``chromium`` package (.ci/run installs it). Where it is absent the browser
checks are skipped with a reason, except under CI (``CI=true``), where they fail.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import tempfile
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from adaptarm import cli
from adaptarm.report_html import flatten, fmt_value, to_toml

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# records, after the page has loaded, whether every <img> decoded (complete, natural size > 0)
CHECK_SCRIPT = """<script>window.addEventListener('load', function () {
  var r = [];
  document.querySelectorAll('img').forEach(function (i) {
    r.push({id: i.id, complete: i.complete, w: i.naturalWidth, h: i.naturalHeight});
  });
  var p = document.createElement('pre'); p.id = 'adaptarm-check';
  p.textContent = JSON.stringify(r); document.body.appendChild(p);
});</script>"""


def _need_chromium():
    if CHROMIUM is None:
        if IN_CI:
            pytest.fail("CI=true but chromium is not installed (.ci/run installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium); checked in CI")


def _chromium(*args: str, timeout: float = 90) -> subprocess.CompletedProcess:
    """Headless Chromium on a page; a browser that hangs (seen once in about twenty CI runs
    of a loaded machine, a screenshot that never ended) is killed and started once more, on
    a new profile."""
    try:
        return _chromium_once(*args, timeout=timeout)
    except subprocess.TimeoutExpired:
        return _chromium_once(*args, timeout=timeout)


def _chromium_once(*args: str, timeout: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={profile}",
            "--enable-logging=stderr",
            "--v=0",
            "--host-resolver-rules=MAP * ~NOTFOUND",
            *args,
        ]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _console_messages(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ":CONSOLE" in ln or "Uncaught" in ln]


def browser_check(report: Path, tmp: Path) -> tuple[list[dict], list[str], str]:
    """Load ``report`` with the check script injected: (images, console messages, DOM)."""
    page = tmp / f"checked-{report.parent.name}.html"
    page.write_text(report.read_text().replace("</body>", CHECK_SCRIPT + "</body>"))
    proc = _chromium("--virtual-time-budget=5000", "--dump-dom", page.as_uri())
    m = re.search(r'<pre id="adaptarm-check">(.*?)</pre>', proc.stdout, re.S)
    assert m, f"the page did not finish loading: {proc.stderr[-2000:]}"
    return json.loads(m.group(1)), _console_messages(proc.stderr), proc.stdout


def screenshot(report: Path, png: Path) -> np.ndarray:
    import matplotlib.image

    proc = _chromium(
        "--virtual-time-budget=5000",
        "--run-all-compositor-stages-before-draw",
        f"--screenshot={png}",
        "--window-size=1200,900",
        report.as_uri(),
    )
    assert png.exists(), proc.stderr[-2000:]
    return matplotlib.image.imread(png)


class _Cells(HTMLParser):
    """The metric cells (``data-run``, ``data-key`` -> text) of a report's metrics table."""

    def __init__(self):
        super().__init__()
        self.cells: dict[tuple[str, str], str] = {}
        self._cur = None

        self._summary = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "td" and "data-key" in a:
            self._cur = (a["data-run"], a["data-key"])
            self.cells[self._cur] = ""
        self._summary = self._summary or tag == "summary"

    def handle_endtag(self, tag):
        if tag == "td":
            self._cur = None
        if tag == "summary":
            self._summary = False

    def handle_data(self, data):
        if self._cur is not None and not self._summary:  # a folded list's label is no value
            self.cells[self._cur] += data


def _numbers(text: str) -> list[float | None]:
    return [
        None if tok == "n/a" else float(tok)
        for tok in re.findall(r"n/a|[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?|nan|inf", text)
    ]


def assert_table_matches(dom: str, expected: dict[str, dict]):
    """Every number of ``expected`` (run -> metrics dict) is in the table to 6 digits."""
    parser = _Cells()
    parser.feed(dom)
    checked = 0
    for run, metrics in expected.items():
        for key, value in flatten(metrics).items():
            if isinstance(value, str):
                assert parser.cells[(run, key)] == value
                continue
            cell = parser.cells[(run, key)]
            want = value if isinstance(value, list) else [value]
            for w in want:  # words and flags in a list of numbers ("not excited", excited)
                if isinstance(w, (str, bool)):
                    assert str(w).lower() in cell.lower(), (run, key, cell, w)
            want = [w for w in want if not isinstance(w, (str, bool))]
            if not want:
                continue
            shown = _numbers(cell)
            assert len(shown) == len(want), (run, key, shown, want)
            for s, w in zip(shown, want, strict=True):
                if w is None or s is None:
                    assert s is w is None or (w is None and s is None), (run, key)
                else:
                    assert math.isclose(s, w, rel_tol=1e-5, abs_tol=1e-300), (run, key, s, w)
                checked += 1
    assert checked >= 10


# ------------------------------------------------------------------------------- the folders
@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """One folder of each kind: paper (1.5 s), run (1 s, continuous) and a sweep of 4 runs."""
    tmp = tmp_path_factory.mktemp("reports")
    assert cli.main(["paper", "--out", str(tmp / "paper"), "--duration", "1.5", "--quiet"]) == 0
    scn = tmp / "short.toml"
    scn.write_text(
        (EXAMPLES / "paper.toml").read_text().replace("duration = 5.0", "duration = 1.0")
    )
    assert cli.main(["run", str(scn), "--out", str(tmp / "run"), "--quiet"]) == 0
    sweep = tmp / "sweep.toml"
    sweep.write_text(
        f'base = "{scn}"\nruns = 4\nseed = 3\nchunk_size = 2\n'
        '[set]\n"simulation.mode" = "sampled"\n"simulation.duration" = 0.5\n'
        '[vary]\n"plant.input_scaling" = { uniform = [0.4, 1.2] }\n'
    )
    assert (
        cli.main(
            ["sweep", str(sweep), "--out", str(tmp / "sweep"), "--workers", "1", "--no-progress"]
        )
        == 0
    )
    return {"paper": tmp / "paper", "run": tmp / "run", "sweep": tmp / "sweep"}


def _expected_metrics(kind: str, folder: Path) -> dict[str, dict]:
    if kind == "paper":
        return json.loads((folder / "metrics.json").read_text())["runs"]
    if kind == "run":  # the changes have a section of their own (tests/test_cli_changes.py)
        m = json.loads((folder / "metrics.json").read_text())
        return {
            m["controller"]: {
                k: v for k, v in m.items() if k not in ("changes", "recovery_threshold")
            }
        }
    stats = json.loads((folder / "summary.json").read_text())["statistics"]
    out: dict[str, dict] = {}
    for col, st in stats.items():
        for name, val in (st or {}).items():
            out.setdefault(name, {})[col] = val
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["paper", "run", "sweep"])
def test_report_is_self_contained(folders, kind):
    folder = folders[kind]
    text = (folder / "report.html").read_text()
    # nothing is fetched: no external src/href, no script at all
    assert not re.search(r'(src|href)\s*=\s*"(?!data:|#)', text)
    assert "<script" not in text and "http://" not in text and "https://" not in text
    pngs = sorted(folder.glob("*.png")) + sorted((folder / "plots").glob("*.png"))
    assert pngs and text.count('src="data:image/png;base64,') == len(pngs)
    assert f"adaptarm {__import__('adaptarm').__version__}" in text
    assert f"adaptarm {kind}" in text  # the command that made it
    assert "(TOML)" in text and "Controller gains" in text
    if kind == "paper":
        assert (folder / "animation.gif").exists() and 'src="data:image/gif;base64,' in text
        assert (folder / "report.md").exists()  # kept beside report.html


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["paper", "run", "sweep"])
def test_report_in_headless_chromium(folders, kind, tmp_path):
    _need_chromium()
    folder = folders[kind]
    report = folder / "report.html"
    images, console, dom = browser_check(report, tmp_path)
    assert console == []
    n_img = report.read_text().count("<img ")
    assert len(images) == n_img >= 3
    bad = [im for im in images if not (im["complete"] and im["w"] > 0 and im["h"] > 0)]
    assert bad == []
    if kind == "paper":
        anim = [im for im in images if im["id"] == "animation"]
        assert len(anim) == 1 and anim[0]["w"] > 100
    assert_table_matches(dom, _expected_metrics(kind, folder))
    img = screenshot(report, tmp_path / f"{kind}.png")
    assert img.shape[0] >= 800 and img.shape[1] >= 1100
    rgb = img[..., :3]
    assert rgb.std() > 0.05  # not one flat colour
    assert (rgb.mean(axis=-1) < 0.5).mean() > 0.005  # dark text and lines are drawn


def test_browser_check_sees_broken_pages(tmp_path):
    """The checks can fail: a broken image, a console error and an uncaught exception."""
    _need_chromium()
    bad = tmp_path / "bad" / "report.html"
    bad.parent.mkdir()
    bad.write_text(
        '<!DOCTYPE html><html><body><img src="data:image/png;base64,AAAA">'
        '<script>console.error("boom"); undefinedFunction();</script></body></html>'
    )
    images, console, _ = browser_check(bad, tmp_path)
    assert images[0]["complete"] and images[0]["w"] == 0
    assert any("boom" in c for c in console) and any("Uncaught" in c for c in console)


# --------------------------------------------------------------------------- the parts alone
def test_scenario_toml_round_trips():
    """The TOML in the report reads back (tomllib) as the scenario, unset values left out."""
    import adaptarm

    scn = json.loads(json.dumps(adaptarm.load_scenario(EXAMPLES / "real_robot.toml").to_dict()))
    back = tomllib.loads(to_toml(scn))

    def strip(d):
        return {k: strip(v) if isinstance(v, dict) else v for k, v in d.items() if v is not None}

    assert back == strip(scn)
    odd = {
        "title": 'a "quoted" \\ name',
        "sec": {
            "dotted.key": [1, 2.5, -0.0],
            "flag": True,
            "inline": {"lambda": 5.0, "x y": "z"},
            "big": 1e300,
            "inf": float("inf"),
        },
    }
    assert tomllib.loads(to_toml(odd)) == odd


def test_metric_values_format():
    assert fmt_value([0.0123456789, None, 2]) == "[0.0123457, n/a, 2]"
    assert fmt_value(True) == "true" and fmt_value("adaptive") == "adaptive"


@pytest.mark.slow
def test_animate_refreshes_report(folders, tmp_path):
    """`adaptarm animate RUN_DIR` writes animation.gif and embeds it in the report.html."""
    run = tmp_path / "run"
    shutil.copytree(folders["run"], run)
    before = (run / "report.html").read_text()
    assert 'id="animation"' not in before
    assert cli.main(["animate", str(run), "--speed", "2"]) == 0
    after = (run / "report.html").read_text()
    assert (run / "animation.gif").exists() and 'id="animation"' in after

    def strip(t):
        return re.sub(
            r"<!-- adaptarm:animation -->.*<!-- /adaptarm:animation -->", "", t, flags=re.S
        )

    assert strip(after) == strip(before)  # the rest of the report is unchanged


def test_metrics_table_holds_every_number_folded_or_not():
    from adaptarm.report_html import metrics_table

    m = {
        "run": {
            "final_parameters": [0.1 * k - 1.0 for k in range(20)],
            "V": {"V0": 7.25},
            "law": "adaptive",
            "missing": None,
        }
    }
    table = metrics_table(m)
    assert "<details><summary>20 values</summary>" in table
    assert_table_matches(table, m)
    with pytest.raises(AssertionError):
        assert_table_matches(table, {"run": dict(m["run"], V={"V0": 7.26})})


def test_metrics_table_rows_say_their_units():
    """A run's metrics with metrics.json's ``units``: each metric's row header carries its
    unit; the cells keep their keys."""
    from adaptarm.analysis.metrics import METRIC_UNITS
    from adaptarm.report_html import metrics_table

    m = {
        "rms_error": [0.1, 0.2],
        "max_abs_torque": [3.0, 4.0],
        "lyapunov": {"V0": 1.0, "max_increase": 0.0},
        "controller": "adaptive",
        "units": {k: METRIC_UNITS[k] for k in ("rms_error", "max_abs_torque", "lyapunov")},
    }
    table = metrics_table({"adaptive": m})
    assert "<th>rms_error (rad)</th>" in table and "<th>max_abs_torque (N m)</th>" in table
    assert "<th>lyapunov.V0 (J (V of Eq. A1))</th>" in table and "<th>controller</th>" in table
    assert 'data-key="rms_error"' in table


@pytest.mark.slow
def test_svg_figures_show_in_headless_chromium(tmp_path):
    """With --format svg the report embeds the SVG figures themselves, and Chromium draws
    every one of them."""
    _need_chromium()
    scn = tmp_path / "short.toml"
    scn.write_text(
        (EXAMPLES / "paper.toml").read_text().replace("duration = 5.0", "duration = 1.0")
    )
    out = tmp_path / "svg"
    assert cli.main(["run", str(scn), "--out", str(out), "--format", "svg", "--quiet"]) == 0
    report = out / "report.html"
    svgs = sorted(out.glob("*.svg"))
    assert svgs and report.read_text().count('src="data:image/svg+xml;base64,') == len(svgs)
    images, console, _ = browser_check(report, tmp_path)
    assert console == [] and len(images) == len(svgs)
    assert all(im["complete"] and im["w"] > 300 and im["h"] > 100 for im in images), images
