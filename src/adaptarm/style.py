"""The look of every adaptarm figure: fonts, sizes, layout, units, events, thinning, saving.

Every figure of :mod:`adaptarm.plots`, the sweep's, the comparison's, the drift monitor's and the
animation take their fonts and sizes from :data:`RC`, their layout from :func:`figure` (fixed
margins in inches, so a figure is laid out without a drawing pass of its own and drawn once,
when it is saved), their time markers from :func:`run_events` and :func:`mark_events` (read from
the run's own Result and scenario: a payload change, a step or ramp of A, the start of a rest of
the desired motion, torque-limit hits) and are written by :func:`save` in one of
:data:`FORMATS`.

Series are thinned for drawing only (:func:`thin`): at most two points per pixel column, the
smallest and the largest of the samples that fall into the column, so the drawn envelope is the
one of every sample.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: figure formats adaptarm writes (``--format``)
FORMATS = ("png", "svg", "pdf")

#: resolution of PNG figures, dots per inch
DPI = 110

#: Matplotlib settings of every adaptarm figure (sizes in points)
RC = {
    "font.size": 10.0,
    "axes.titlesize": 11.0,
    "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "legend.fontsize": 8.5,
    "figure.titlesize": 12.0,
    "lines.linewidth": 1.3,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.axisbelow": True,
    "legend.framealpha": 0.85,
    "path.simplify": True,
    "svg.fonttype": "none",  # text stays text in SVG
    "pdf.fonttype": 42,  # TrueType fonts in PDF (editable, accepted by journals)
    "axes.formatter.use_mathtext": False,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
}

#: fixed margins of a figure, inches: left (y tick labels and label), right, bottom (x tick
#: labels and label), top without and with a title, between rows (without and with x labels),
#: between columns
MARGIN = {
    "left": 0.95,
    "right": 0.2,
    "bottom": 0.55,
    "top": 0.2,
    "title": 0.5,
    "hspace": 0.18,
    "hspace_labels": 0.6,
    "wspace": 0.95,
}

#: the points per pixel column a thinned series keeps (its minimum and maximum)
POINTS_PER_COLUMN = 2

#: the resolution, dots per inch, series are thinned for: finer than the PNG's, so that a
#: vector figure printed at its size shows the same envelope
THIN_DPI = 150


@contextlib.contextmanager
def context():
    """Matplotlib's settings of :data:`RC` for the figures made inside the block."""
    import matplotlib

    with matplotlib.rc_context(RC):
        yield


def styled(make):
    """Decorator: ``make`` builds its figure under :data:`RC` (fonts, sizes, line widths)."""
    import functools

    @functools.wraps(make)
    def wrapper(*args, **kwargs):
        with context():
            return make(*args, **kwargs)

    return wrapper


def figure(
    nrows: int = 1,
    ncols: int = 1,
    *,
    width: float = 7.0,
    height: float | None = None,
    row_height: float = 2.0,
    sharex: bool = False,
    sharey=False,
    title: str | None = None,
    xlabels_every_row: bool = False,
    margin: dict | None = None,
):
    """A Figure with an (nrows, ncols) grid of axes and fixed margins.

    Parameters
    ----------
    nrows, ncols : int
        The grid.
    width, height : float
        The figure's size, inches (``height`` default: ``row_height`` per row and the margins).
    row_height : float
        Height of one row of axes, inches.
    sharex, sharey
        As for :meth:`matplotlib.figure.Figure.subplots`.
    title : str, optional
        The figure's title (``suptitle``), in a band of its own above the axes.
    xlabels_every_row : bool
        Leave room for x tick labels and an x label under every row (not only the last).
    margin : dict, optional
        Margins (inches) that replace those of :data:`MARGIN`.

    Returns
    -------
    fig, axes
        The :class:`~matplotlib.figure.Figure` (not registered with pyplot: it needs no
        closing) and the (nrows, ncols) array of axes.
    """
    from matplotlib.figure import Figure

    m = dict(MARGIN, **(margin or {}))
    top = m["title"] if title else m["top"]
    hspace = m["hspace_labels"] if (xlabels_every_row or not sharex) else m["hspace"]
    if height is None:
        height = nrows * row_height + (nrows - 1) * hspace + m["bottom"] + top
    with context():
        fig = Figure(figsize=(width, height), dpi=DPI)
        axes = fig.subplots(nrows, ncols, sharex=sharex, sharey=sharey, squeeze=False)
    inner_h = height - m["bottom"] - top
    inner_w = width - m["left"] - m["right"]
    row_h = (inner_h - (nrows - 1) * hspace) / nrows
    col_w = (inner_w - (ncols - 1) * m["wspace"]) / ncols
    fig.subplots_adjust(
        left=m["left"] / width,
        right=1 - m["right"] / width,
        bottom=m["bottom"] / height,
        top=1 - top / height,
        hspace=hspace / max(row_h, 1e-3),
        wspace=m["wspace"] / max(col_w, 1e-3),
    )
    if title:
        fig.suptitle(title, y=1 - 0.12 / height, va="top", fontsize=RC["figure.titlesize"])
    return fig, axes


def columns_of(ax) -> int:
    """The width of ``ax`` in columns of :data:`THIN_DPI` (what a series needs to be drawn)."""
    fig = ax.get_figure()
    width = fig.get_figwidth() * ax.get_position().width
    return max(int(math.ceil(width * THIN_DPI)), 16)


def thin(t, y, columns: int):
    """``(t, y)`` thinned for drawing: at most :data:`POINTS_PER_COLUMN` points per column.

    The samples are cut into ``columns`` runs of consecutive samples; of each run the first
    occurrences of its smallest and its largest value are kept, in time order (NaN is kept
    where a run holds only NaN: a gap stays a gap). A series short enough is returned as it is.

    Parameters
    ----------
    t : ndarray, shape (N,)
    y : ndarray, shape (N,) or (N, k)
    columns : int

    Returns
    -------
    t, y
        ``t`` of shape (M,) and ``y`` of shape (M,) for a 1-D ``y``; for a 2-D ``y``, a list of k
        (t, y) pairs, one per column of ``y`` (each column keeps its own extremes).
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if y.ndim == 2:
        return [thin(t, y[:, j], columns) for j in range(y.shape[1])]
    n = t.size
    if n <= POINTS_PER_COLUMN * columns or columns < 1:
        return t, y
    size = -(-n // columns)  # samples per run
    runs = -(-n // size)
    pad = runs * size - n
    v = np.concatenate((y, np.full(pad, np.nan))) if pad else y
    v = v.reshape(runs, size)
    lo = np.where(np.isnan(v), np.inf, v).argmin(axis=1)
    hi = np.where(np.isnan(v), -np.inf, v).argmax(axis=1)
    base = np.arange(runs) * size
    idx = np.stack((np.minimum(lo, hi), np.maximum(lo, hi)), axis=1) + base[:, None]
    idx = idx.reshape(-1)
    keep = np.ones(idx.size, bool)
    keep[1:] = idx[1:] != idx[:-1]
    idx = idx[keep]
    idx = idx[idx < n]
    if idx[0] != 0:
        idx = np.concatenate(([0], idx))
    if idx[-1] != n - 1:
        idx = np.concatenate((idx, [n - 1]))
    return t[idx], y[idx]


def plot(ax, t, y, *args, **kwargs):
    """``ax.plot(t, y, ...)`` of the series thinned to the axes' width (:func:`thin`); one
    Line2D per column of a 2-D ``y``. Returns the lines."""
    cols = columns_of(ax)
    y = np.asarray(y, float)
    if y.ndim == 1:
        return ax.plot(*thin(t, y, cols), *args, **kwargs)
    lines = []
    for tt, yy in thin(t, y, cols):
        lines += ax.plot(tt, yy, *args, **kwargs)
        kwargs.pop("label", None)
    return lines


# ------------------------------------------------------------------------------------ units
_TWO_LINK_UNITS = ("kg m²", "kg m²", "kg m²", "N m", "N m", "kg m²", "kg m²", "N m")
_URDF_UNITS = {
    "m": "kg",
    "mx": "kg m",
    "my": "kg m",
    "mz": "kg m",
    "Ixx": "kg m²",
    "Ixy": "kg m²",
    "Iyy": "kg m²",
    "Ixz": "kg m²",
    "Iyz": "kg m²",
    "Izz": "kg m²",
}
_FRICTION_UNITS = {"armature": "kg m²", "viscous": "N m s/rad", "coulomb": "N m"}


def parameter_unit(name: str, robot: str | None = None) -> str:
    """The SI unit of the parameter ``name`` of robot ``robot``, or "" where it is not
    known: the two-link arm's P1..P8 (Eq. 25: inertias kg m², gravity torques N m), a URDF
    robot's base parameters (``<joint>|<body>.<m, mx.., Ixx..>``: those of the base column
    they are named by) and the friction columns (armature kg m², viscous N m s/rad, Coulomb
    N m; for a revolute joint)."""
    head = name.rsplit("_", 1)[0]
    if head in _FRICTION_UNITS and name[len(head) + 1 :].isdigit():
        return _FRICTION_UNITS[head]
    if "|" in name and "." in name:
        return _URDF_UNITS.get(name.rsplit(".", 1)[1].rstrip("+"), "")
    if robot == "two-link-paper" and name.startswith("P") and name[1:].isdigit():
        k = int(name[1:])
        return _TWO_LINK_UNITS[k - 1] if 1 <= k <= 8 else ""
    return ""


def label(quantity: str, unit: str | None) -> str:
    """An axis label ``quantity [unit]`` (``[1]`` for a ratio: unit ``"1"``)."""
    return f"{quantity} [{unit}]" if unit else quantity


def robot_name(result) -> str | None:
    """The ``robot.model`` of the run's scenario (None for a URDF file or without one)."""
    scn = result.scenario or {}
    return (scn.get("robot") or {}).get("model")


# ----------------------------------------------------------------------------------- events
@dataclass(frozen=True)
class Event:
    """A time a plot of a run marks.

    Attributes
    ----------
    kind : str
        ``"payload"`` (the payload is attached), ``"scaling"`` (a step of A, or the start of
        a ramp of A that lasts ``duration``) or ``"rest"`` (the desired motion comes to rest:
        a dwell at a waypoint, or held at its last point).
    t : float
        When, s.
    duration : float
        0, or how long it lasts (a ramp of A), s.
    text : str
        What it is, for a legend.
    """

    kind: str
    t: float
    duration: float = 0.0
    text: str = ""


#: how each kind is drawn
EVENT_STYLE = {
    "payload": {"color": "C3", "ls": ":", "lw": 1.6},
    "scaling": {"color": "C4", "ls": "-.", "lw": 1.4},
    "rest": {"color": "0.45", "ls": "--", "lw": 0.9},
}
#: torque-limit hits: a shaded span
LIMIT_STYLE = {"color": "C3", "alpha": 0.14, "lw": 0}


def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict) and not hasattr(d, "get"):
            return None
        d = d.get(k)
        if d is None:
            return None
    return d


def run_events(result) -> list[Event]:
    """The events of a run inside its time span, from the Result and the scenario that made
    it: the payload change (``parameter_change_at``), the step or ramp of A
    (``plant.input_scaling_change``) and where the desired motion comes to rest (a cubic's
    t_f, each waypoint move's end)."""
    t = np.asarray(result.t, float)
    if t.size == 0:
        return []
    t0, t1 = float(t[0]), float(t[-1])
    out: list[Event] = []
    at = getattr(result, "parameter_change_at", None)
    if at is not None:
        out.append(Event("payload", float(at), 0.0, f"payload attached, t = {at:g} s"))
    scn = result.scenario or {}
    change = _get(scn, "plant", "input_scaling_change")
    if change is not None:
        kind, when = change.get("kind"), float(change.get("at", 0.0))
        if kind == "ramp":
            dur = float(change.get("duration", 0.0))
            out.append(Event("scaling", when, dur, f"A ramps from t = {when:g} s over {dur:g} s"))
        else:
            out.append(Event("scaling", when, 0.0, f"A steps at t = {when:g} s"))
    traj = scn.get("trajectory") if hasattr(scn, "get") else None
    if traj:
        rests = []
        if traj.get("kind", "cubic") == "cubic" and traj.get("tf") is not None:
            rests = [float(traj["tf"])]
        elif traj.get("kind") == "waypoints" and traj.get("durations"):
            dwell = float(traj.get("dwell", 0.0) or 0.0)
            start, durs = 0.0, [float(d) for d in traj["durations"]]
            for k, d in enumerate(durs):
                end = start + d
                if dwell > 0 or k == len(durs) - 1:
                    rests.append(end)
                start = end + dwell
        for r in rests:
            out.append(Event("rest", r, 0.0, "desired motion at rest"))
    return [e for e in out if t0 <= e.t <= t1 or (e.duration and e.t < t1)]


def torque_limit(result):
    """The actuators' limits |tau_i| <= limit_i of the run's scenario (N m or N; inf where a
    joint has none), or None: ``plant.torque_limit``, else the robot's own limits."""
    scn = result.scenario
    if not scn or "plant" not in scn:
        return None
    value = scn["plant"].get("torque_limit")
    if isinstance(value, str):  # "none"
        return None
    if value is None:
        from .errors import AdaptarmError

        try:
            from .models import model_of

            value = getattr(model_of(scn["robot"]), "torque_limits", None)
        except (AdaptarmError, KeyError, ImportError):
            return None
    if value is None:
        return None
    lim = np.asarray(value, float).reshape(-1)
    return lim if lim.size == result.dof else None


def limit_spans(t, tau, limit) -> list[list[tuple[float, float]]]:
    """Per joint, the spans (t_a, t_b) where |tau_i| reaches its limit (the plant saturates
    it there); [] per joint without a limit or without a hit."""
    t = np.asarray(t, float)
    tau = np.asarray(tau, float)
    n = tau.shape[1]
    if limit is None:
        return [[] for _ in range(n)]
    from .analysis.excitation import spans_of

    out: list[list[tuple[float, float]]] = []
    for i in range(n):
        lim = float(limit[i])
        if not math.isfinite(lim):
            out.append([])
            continue
        hit = np.abs(tau[:, i]) >= lim * (1 - 1e-9)
        out.append(list(spans_of(t, hit)) if hit.any() else [])
    return out


def _merge(spans: list[list[tuple[float, float]]]) -> list[tuple[float, float]]:
    allspans = sorted(s for joint in spans for s in joint)
    out: list[list[float]] = []
    for a, b in allspans:
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def hits_of(result, tau_limit=None) -> list[tuple[float, float]]:
    """The spans where any joint of ``result`` is at its torque limit (``tau_limit``, default
    the scenario's: :func:`torque_limit`), merged."""
    limit = tau_limit if tau_limit is not None else torque_limit(result)
    return _merge(limit_spans(result.t, result.tau, limit)) if limit is not None else []


def mark_events(ax, events, spans=(), *, legend: bool = True) -> None:
    """Mark ``events`` (vertical lines; a ramp as a band) and shade ``spans`` (torque-limit
    hits) on ``ax``; with ``legend``, each kind is labelled once (for the axes' legend)."""
    seen: set[str] = set()
    for ev in events:
        style = EVENT_STYLE[ev.kind]
        text = ev.text if (legend and ev.kind not in seen) else None
        seen.add(ev.kind)
        ax.axvline(ev.t, label=text, zorder=1.5, **style)
        if ev.duration > 0:
            ax.axvspan(ev.t, ev.t + ev.duration, color=style["color"], alpha=0.08, lw=0)
    for k, (a, b) in enumerate(spans):
        ax.axvspan(
            a, b, label="torque limit hit" if legend and k == 0 else None, zorder=0.5, **LIMIT_STYLE
        )


def mark_run(axes, result, *, tau_limit=None, per_joint: bool = False) -> None:
    """Mark the events of ``result`` (:func:`run_events`) and its torque-limit hits on every
    axes of ``axes``: with ``per_joint``, axes i shades joint i's hits; otherwise each shades
    every joint's. Only the first axes labels them (for its legend)."""
    events = run_events(result)
    limit = tau_limit if tau_limit is not None else torque_limit(result)
    spans = limit_spans(result.t, result.tau, limit) if limit is not None else None
    for k, ax in enumerate(axes):
        if spans is None:
            mine = []
        elif per_joint:
            mine = spans[k] if k < len(spans) else []
        else:
            mine = _merge(spans)
        mark_events(ax, events, mine, legend=k == 0)


# ------------------------------------------------------------------------------------- axes
_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _power(k: int) -> str:
    return "10" + str(k).translate(_SUPERSCRIPT)


def _log_formatter():
    from matplotlib.ticker import Formatter

    class LogText(Formatter):
        """Decades as 10⁻³; over less than two decades also 2 and 5 times a decade
        (2×10⁻³), over less than one also 3 and 7 times: plain text, no mathtext to typeset."""

        def __call__(self, x, pos=None):
            if not (x > 0 and math.isfinite(x)):
                return ""
            k = math.floor(math.log10(x) + 1e-9)
            mant = x / 10.0**k
            if abs(mant - 1.0) < 1e-6:
                return _power(k)
            lo, hi = sorted(self.axis.get_view_interval()) if self.axis is not None else (1, 1e9)
            span = math.log10(hi / lo) if lo > 0 else 9.0
            marks = (2, 3, 5, 7) if span < 1.0 else (2, 5) if span < 2.0 else ()
            for m in marks:
                if abs(mant - m) < 1e-6:
                    return f"{m}×{_power(k)}"
            return ""

    return LogText


#: minor ticks of a log axis only over fewer decades than this (beyond, they are too dense
#: to read and cost a tick object each)
MINOR_DECADES = 3.0


def _minor_locator():
    from matplotlib.ticker import LogLocator

    class FewMinor(LogLocator):
        """Minor ticks 2..9 times each decade over less than :data:`MINOR_DECADES` decades,
        none beyond."""

        def __call__(self):
            lo, hi = sorted(self.axis.get_view_interval())
            if not (lo > 0 and math.log10(hi / lo) < MINOR_DECADES):
                return []
            return super().__call__()

    return FewMinor(subs=np.arange(2.0, 10.0))


def log_axis(ax, axis: str = "y") -> None:
    """A log scale whose ticks read 10⁻³ (and 2×10⁻³ over a short range): plain text, no
    mathtext to typeset; minor ticks only over a few decades."""
    (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
    target = ax.yaxis if axis == "y" else ax.xaxis
    cls = _log_formatter()
    target.set_major_formatter(cls())
    target.set_minor_formatter(cls())
    target.set_minor_locator(_minor_locator())


# ----------------------------------------------------------------------------------- saving
def check_format(fmt: str) -> str:
    """``fmt`` if it is one of :data:`FORMATS`; ValueError otherwise."""
    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    return fmt


def save(fig, path, fmt: str | None = None) -> Path:
    """Write ``fig`` to ``path`` with the suffix of ``fmt`` (default: ``path``'s own, else
    PNG) and close it; returns the path written. A figure for a report is drawn once: for
    ``pdf``, a PNG beside it (what report.html shows; a browser shows no PDF in a page)."""
    path = Path(path)
    fmt = check_format(fmt or (path.suffix.lstrip(".").lower() or "png"))
    path = path.with_suffix("." + fmt)
    with context():
        kw = {"pil_kwargs": {"compress_level": 3}} if fmt == "png" else {}
        fig.savefig(path, format=fmt, dpi=DPI, metadata=_metadata(fmt), **kw)
        if fmt == "pdf":
            fig.savefig(
                path.with_suffix(".png"), format="png", dpi=DPI, pil_kwargs={"compress_level": 3}
            )
    _close(fig)
    return path


def _metadata(fmt: str) -> dict:
    # no creation date: the same run writes the same file
    if fmt == "pdf":
        return {"CreationDate": None, "Creator": "adaptarm"}
    if fmt == "svg":
        return {"Date": None, "Creator": "adaptarm"}
    return {"Software": "adaptarm"}


def _close(fig) -> None:
    import sys

    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close(fig)


__all__ = [
    "FORMATS",
    "DPI",
    "RC",
    "figure",
    "thin",
    "plot",
    "save",
    "run_events",
    "Event",
    "mark_events",
    "mark_run",
    "torque_limit",
    "limit_spans",
    "log_axis",
    "parameter_unit",
    "label",
    "check_format",
    "context",
    "styled",
]
