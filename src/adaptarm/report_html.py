"""One self-contained HTML report per output folder (``report.html``).

Everything is inside the file: the figures and the animation as base64 data URIs, the metrics
table, the scenario as TOML, the controller gains, the version and the command that made it.
No script, stylesheet, font or image is fetched, so it opens offline in any browser.

The report is built from what the folder already holds (``metrics.json``, ``scenario.json``,
``run.json``, the PNG figures, ``animation.gif``; ``summary.json`` and ``sweep.json`` for a
sweep), so it always shows the numbers that were written.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
import shlex
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

REPORT = "report.html"
ANIMATION = "animation.gif"

_STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0 auto;
max-width:1100px;padding:1em 1.5em;color:#1b1f24;background:#fff;line-height:1.45}
h1{font-size:1.5em;margin:.3em 0}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ddd}
.meta{color:#555;font-size:.9em}code,pre{font-family:ui-monospace,Menlo,Consolas,monospace}
pre{background:#f6f8fa;padding:.8em;overflow:auto;font-size:.85em;border-radius:4px}
table{border-collapse:collapse;font-size:.88em;margin:.5em 0}
th,td{border:1px solid #d0d7de;padding:.25em .55em;text-align:left;vertical-align:top}
th{background:#f6f8fa}td.num{font-family:ui-monospace,Menlo,Consolas,monospace;
max-width:48em;word-break:break-word}summary{cursor:pointer;color:#0550ae}
figure{margin:1em 0;display:inline-block;vertical-align:top}
figure img{max-width:100%;border:1px solid #eee}figcaption{font-size:.9em;color:#444}
"""


# --------------------------------------------------------------------------------- formatting
def fmt_number(x) -> str:
    """A number as the report shows it: 6 significant digits (``n/a`` for None)."""
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return f"{x:.6g}" if math.isfinite(x) else str(x)
    return str(x)


def fmt_value(v) -> str:
    """A metric value: a number, a list of numbers ``[a, b]`` or text."""
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    return fmt_number(v)


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as one level with dotted keys (``parameter_error.to_true``)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


# --------------------------------------------------------------------------------------- TOML
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        items = [f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def to_toml(data: dict) -> str:
    """A scenario dict as TOML: top-level dicts become ``[sections]``, nested dicts inline
    tables; a None (unset) value is written as a comment, since TOML has no null."""
    head, body = [], []
    for k, v in data.items():
        if isinstance(v, dict):
            body.append(f"\n[{_toml_key(k)}]")
            for kk, vv in v.items():
                if vv is None:
                    body.append(f"# {_toml_key(kk)}: not set")
                else:
                    body.append(f"{_toml_key(kk)} = {_toml_value(vv)}")
        elif v is None:
            head.append(f"# {_toml_key(k)}: not set")
        else:
            head.append(f"{_toml_key(k)} = {_toml_value(v)}")
    return ("\n".join(head + body)).strip() + "\n"


# ------------------------------------------------------------------------------------ builder
def _e(s) -> str:
    return html.escape(str(s), quote=True)


_MIME = {".png": "image/png", ".gif": "image/gif", ".svg": "image/svg+xml"}


def data_uri(path: Path) -> str:
    """The file as a ``data:`` URI (PNG, GIF or SVG; for a PDF figure, the PNG written beside
    it, since a page cannot show a PDF as an image)."""
    path = Path(path)
    if path.suffix.lower() == ".pdf":
        path = path.with_suffix(".png")
    mime = _MIME[path.suffix.lower()]
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def command_line(argv: Iterable[str] | None = None) -> str:
    """The command that made the output, as typed (``adaptarm run s.toml --out o``)."""
    argv = list(sys.argv if argv is None else argv)
    if argv and os.path.basename(argv[0]) in ("adaptarm", "__main__.py", "cli.py"):
        argv = ["adaptarm", *argv[1:]]
    return shlex.join(argv)


#: lists longer than this are folded (``<details>``) in the metrics table
FOLD = 12


def _cell(v, text: str | None = None) -> str:
    text = _e(fmt_value(v) if text is None else text)
    if isinstance(v, (list, tuple)) and len(v) > FOLD:
        return f"<details><summary>{len(v)} values</summary>{text}</details>"
    return text


def metrics_table(columns: dict[str, dict]) -> str:
    """One column per run, one row per (flattened) metric; cells carry ``data-run`` and
    ``data-key`` so the numbers can be found again. A metric's row says its unit where the
    run's metrics carry a ``units`` mapping (metrics.json's)."""
    flat = {name: flatten(m) for name, m in columns.items()}
    units: dict[str, str] = {}
    for m in columns.values():
        units.update({k: v for k, v in (m.get("units") or {}).items() if isinstance(v, str)})
    keys: list[str] = []
    for m in flat.values():
        keys += [k for k in m if k not in keys]

    def head(k: str) -> str:
        unit = units.get(k.split(".")[0])
        return f"{k} ({unit})" if unit and not k.startswith("units.") else k

    out = [
        '<table class="metrics"><thead><tr><th>metric</th>'
        + "".join(f"<th>{_e(c)}</th>" for c in flat)
        + "</tr></thead><tbody>"
    ]
    for k in keys:
        cells = "".join(
            f'<td class="num" data-run="{_e(c)}" data-key="{_e(k)}">{_cell(m.get(k))}</td>'
            for c, m in flat.items()
        )
        out.append(f"<tr><th>{_e(head(k))}</th>{cells}</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _gain_text(v) -> str:
    if isinstance(v, (list, tuple)) and v and all(isinstance(r, (list, tuple)) for r in v):
        n = len(v)
        if all(len(r) == n for r in v) and all(
            v[i][j] == 0 for i in range(n) for j in range(n) if i != j
        ):
            return "diag(" + ", ".join(fmt_number(float(v[i][i])) for i in range(n)) + ")"
    return fmt_value(v)


def _gain_cell(v) -> str:
    text = _gain_text(v)
    if text.startswith("diag(") or not isinstance(v, (list, tuple)):
        return _e(text)
    if v and all(not isinstance(x, (list, tuple)) and x == v[0] for x in v):
        return _e(f"{fmt_number(v[0])} (each of {len(v)})")
    return _cell(v, text)


def gains_table(gains: dict[str, dict]) -> str:
    """The controller as it ran (``run.json``'s ``controller``), one column per run."""
    keys: list[str] = []
    for g in gains.values():
        keys += [k for k in g if k not in keys]
    out = [
        '<table class="gains"><thead><tr><th>gain</th>'
        + "".join(f"<th>{_e(c)}</th>" for c in gains)
        + "</tr></thead><tbody>"
    ]
    for k in keys:
        out.append(
            f"<tr><th>{_e(k)}</th>"
            + "".join(f'<td class="num">{_gain_cell(g.get(k))}</td>' for g in gains.values())
            + "</tr>"
        )
    out.append("</tbody></table>")
    return "\n".join(out)


_ANIM_START, _ANIM_END = "<!-- adaptarm:animation -->", "<!-- /adaptarm:animation -->"


def animation_section(animation: Path | None) -> str:
    """The "Motion" section with the animation embedded (only the markers when there is none)."""
    body = ""
    if animation is not None:
        body = (
            "<h2>Motion</h2>"
            f'<figure><img id="animation" src="{data_uri(animation)}" alt="animation of the '
            f'arm (solid) and the desired motion (ghost)"><figcaption>the arm (solid) and the '
            f"desired motion (ghost), {_e(animation.name)}</figcaption></figure>"
        )
    return _ANIM_START + body + _ANIM_END


def refresh_animation(folder) -> None:
    """Embed ``folder/animation.gif`` into the existing ``folder/report.html`` (atomically)."""
    from .io import write_text

    path = Path(folder) / REPORT
    text = path.read_text()
    a, b = text.find(_ANIM_START), text.find(_ANIM_END)
    if a < 0 or b < a:
        return
    section = animation_section(_animation(Path(folder)))
    write_text(path, text[:a] + section + text[b + len(_ANIM_END) :])


def build_html(
    *,
    title: str,
    summary: str,
    metrics: dict[str, dict],
    scenarios: dict[str, dict],
    gains: dict[str, dict],
    figures: list[tuple[Path, str]],
    animation: Path | None,
    version: str,
    command: str,
    metrics_caption: str = "Metrics",
    sections: Iterable[tuple[str, str]] = (),
) -> str:
    """The report page: a standalone HTML document (no external resource of any kind).

    ``sections``: (heading, HTML body) pairs shown after the metrics (bodies are trusted
    HTML made by adaptarm, e.g. a comparison's ranked tables)."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f'<meta name="generator" content="adaptarm {_e(version)}">',
        f'<meta name="adaptarm:command" content="{_e(command)}">',
        f"<title>{_e(title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f'<p class="meta">adaptarm {_e(version)} &middot; made by <code>{_e(command)}</code></p>',
        f"<p>{_e(summary)}</p>" if summary else "",
    ]
    if metrics:
        parts += [f"<h2>{_e(metrics_caption)}</h2>", metrics_table(metrics)]
    for heading, body in sections:
        parts += [f"<h2>{_e(heading)}</h2>", body]
    parts.append(animation_section(animation))
    if gains:
        parts += ["<h2>Controller gains</h2>", gains_table(gains)]
    if figures:
        parts.append("<h2>Figures</h2>")
        for path, caption in figures:
            parts.append(
                f'<figure><img src="{data_uri(path)}" alt="{_e(caption)}">'
                f"<figcaption>{_e(caption)} ({_e(path.name)})</figcaption></figure>"
            )
    for label, scn in scenarios.items():
        parts += [
            f"<h2>Scenario{(' ' + _e(label)) if label else ''} (TOML)</h2>",
            f"<pre>{_e(to_toml(scn))}</pre>",
        ]
    parts.append("</body></html>\n")
    return "\n".join(p for p in parts if p)


# ------------------------------------------------------------------------- the three reports
def _read_json(path: Path):
    return json.loads(path.read_text()) if path.exists() else None


def _figures(folder: Path, captions: dict[str, str] | None = None) -> list[tuple[Path, str]]:
    """The figures of ``folder``, one per name: the SVG where there is one (``--format svg``),
    else the PNG (``png``, and the one written beside each PDF of ``--format pdf``); those
    named in ``captions`` (by file name, whatever its suffix) first, in that order."""
    by_stem = {p.stem: p for p in sorted(folder.glob("*.png"))}
    by_stem.update({p.stem: p for p in sorted(folder.glob("*.svg"))})
    caps = {Path(f).stem: c for f, c in (captions or {}).items()}
    named = [by_stem[stem] for stem in caps if stem in by_stem]
    rest = [p for stem, p in sorted(by_stem.items()) if stem not in caps]
    return [(p, caps.get(p.stem, p.stem.replace("_", " "))) for p in named + rest]


def _animation(folder: Path) -> Path | None:
    p = folder / ANIMATION
    return p if p.exists() else None


def _version() -> str:
    from ._version import __version__

    return __version__


#: what the "Before and after each change" table shows: (key, label, unit)
CHANGE_ROWS = (
    ("rms_error", "RMS of |e|", "rad"),
    ("final_error", "|e| at the end", "rad"),
    ("max_error", "max |e|", "rad"),
    ("peak_torque", "max |tau_i|", "N m"),
    ("rms_torque", "RMS of |tau|", "N m"),
    ("parameter_error", "|P_hat - M(A_hat A^-1) P| at the end", "units of P"),
)


def changes_section(changes: list[dict], threshold) -> str:
    """The metrics before and after each change (metrics.json's ``changes``) and the recovery
    time: one table per change, one column per window."""
    out = []
    for c in changes:
        rt = c.get("recovery_time")
        rec = (
            f"recovery time {fmt_number(rt)} s"
            if rt is not None
            else "not recovered by the end of the run"
        )
        out.append(
            f"<p><b>{_e(c.get('change'))} at t = {_e(fmt_number(c.get('at')))} s</b>: "
            f"{_e(rec)} (until |e| stays below {_e(fmt_number(threshold))} rad).</p>"
        )
        wins = [(name, c.get(name)) for name in ("before", "after")]
        out.append(
            '<table class="changes"><thead><tr><th>metric</th>'
            + "".join(
                f"<th>{name} ({_e(fmt_number(w['from']))} to {_e(fmt_number(w['to']))} s)</th>"
                if w
                else f"<th>{name} (no sample)</th>"
                for name, w in wins
            )
            + "</tr></thead><tbody>"
        )
        for key, label, unit in CHANGE_ROWS:
            cells = "".join(
                f'<td class="num" data-window="{name}" data-key="{key}">'
                f"{_e(fmt_number((w or {}).get(key)))}</td>"
                for name, w in wins
            )
            out.append(f"<tr><th>{_e(label)} ({_e(unit)})</th>{cells}</tr>")
        out.append("</tbody></table>")
    return "\n".join(out)


def run_report(folder, *, command: str | None = None) -> str:
    """report.html of an ``adaptarm run`` folder (with the metrics before and after each
    change of the plant where the run has one)."""
    folder = Path(folder)
    metrics = _read_json(folder / "metrics.json") or {}
    changes = metrics.get("changes") or []
    threshold = metrics.get("recovery_threshold")
    metrics = {k: v for k, v in metrics.items() if k not in ("changes", "recovery_threshold")}
    scenario = _read_json(folder / "scenario.json")
    run = _read_json(folder / "run.json") or {}
    law = metrics.get("controller") or "run"
    mode = (scenario or {}).get("simulation", {}).get("mode", "")
    robot = (scenario or {}).get("robot", {})
    what = robot.get("model") or robot.get("urdf") or "robot"
    return build_html(
        title=f"adaptarm run: {what}, {law}",
        summary=(
            f"One run of {what} under the {law} law, {fmt_number(metrics.get('duration'))} s "
            f"({mode} simulation)."
            if mode
            else "."
        ),
        metrics={law: metrics},
        scenarios={"": scenario} if scenario else {},
        gains={law: run["controller"]} if run.get("controller") else {},
        figures=_figures(folder),
        animation=_animation(folder),
        version=run.get("adaptarm_version") or _version(),
        command=command or command_line(),
        sections=[("Before and after each change", changes_section(changes, threshold))]
        if changes
        else (),
    )


def paper_report(
    folder, results: dict, *, figures: dict[str, str] | None = None, command: str | None = None
) -> str:
    """report.html of the ``adaptarm paper`` folder (``results``: run name -> Result)."""
    folder = Path(folder)
    metrics = _read_json(folder / "metrics.json") or {}
    return build_html(
        title="adaptarm: the paper's Section 4 study",
        summary=(
            "Planar two-link arm (Eq. 25, Table 1) whose actuators deliver only 60 % of the "
            "commanded torque (true A = diag(0.6, 0.6)), controlled with the fixed guess "
            "A_hat = I: without adaptation (P_hat = P_hat(0), Sec. 4.2) and with the "
            "adaptive law of Eqs. (17), (18) and (23)."
        ),
        metrics=metrics.get("runs", {}),
        scenarios={name: res.scenario for name, res in results.items() if res.scenario},
        gains={name: res.controller for name, res in results.items()},
        figures=_figures(folder, figures),
        animation=_animation(folder),
        version=next(iter(results.values())).version if results else _version(),
        command=command or command_line(),
    )


def sweep_report(folder, *, command: str | None = None) -> str:
    """report.html of an ``adaptarm sweep`` folder (statistics over the runs, figures)."""
    folder = Path(folder)
    summary = _read_json(folder / "summary.json") or {}
    state = _read_json(folder / "sweep.json") or {}
    stats = {k: v for k, v in (summary.get("statistics") or {}).items() if v}
    columns: dict[str, dict] = {}
    for col, st in stats.items():
        for name, val in st.items():
            columns.setdefault(name, {})[col] = val
    base = state.get("base")
    counts = (
        f"{summary.get('runs', '?')} runs, {summary.get('ok', '?')} ok, "
        f"{summary.get('failed', '?')} failed, seed {summary.get('seed', '?')}; worst runs "
        f"by final error: {summary.get('worst_runs_by_final_error', [])}."
    )
    return build_html(
        title="adaptarm sweep" + (f": {Path(state['source']).name}" if state.get("source") else ""),
        summary=counts,
        metrics=columns,
        metrics_caption="Statistics over the successful runs",
        scenarios={"(base)": base} if base else {},
        gains={"base": base["controller"]} if base and "controller" in base else {},
        figures=_figures(folder / "plots") + _figures(folder),
        animation=_animation(folder),
        version=_version(),
        command=command or command_line(),
    )


def write_report(
    folder,
    kind: str,
    *,
    results: dict | None = None,
    figures: dict[str, str] | None = None,
    command: str | None = None,
) -> Path:
    """Write ``folder/report.html`` (atomically) for a ``paper``, ``run`` or ``sweep`` folder."""
    from .io import write_text

    folder = Path(folder)
    if kind == "run":
        text = run_report(folder, command=command)
    elif kind == "paper":
        text = paper_report(folder, results or {}, figures=figures, command=command)
    elif kind == "sweep":
        text = sweep_report(folder, command=command)
    else:
        raise ValueError(f"unknown report kind {kind!r}")
    write_text(folder / REPORT, text)
    return folder / REPORT


__all__ = [
    "write_report",
    "build_html",
    "to_toml",
    "metrics_table",
    "fmt_value",
    "flatten",
    "refresh_animation",
    "command_line",
    "REPORT",
    "ANIMATION",
]
