"""``adaptarm paper --out DIR``: reproduce the paper's Section 4 (non-adaptive and adaptive runs
of the two-link arm with A = 0.6 I, A_hat = I): figures 1-7, V(t), metrics.json and report.md."""

from __future__ import annotations

from pathlib import Path

from ._overrides import add_set_option


def add_parser(sub) -> None:
    """Register the ``paper`` subcommand."""
    p = sub.add_parser("paper", help="reproduce the paper's Section 4 study", description=__doc__)
    p.add_argument("--out", default="paper-out", help="output folder (default: paper-out)")
    p.add_argument("--duration", type=float, default=None, help="horizon in s (default 5)")
    add_set_option(
        p,
        "KEY is a key of the paper's scenario (as examples/paper.toml), changed "
        "in both runs: --set 'controller.Ki=[0, 0]'",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the figures (and animation)")
    p.add_argument(
        "--no-animation", action="store_true", help="skip animation.gif (the adaptive run's motion)"
    )
    p.add_argument(
        "--quiet",
        "--no-progress",
        action="store_true",
        dest="quiet",
        help="no progress bar (shown on a terminal for runs longer than 2 s; --no-progress, "
        "as sweep and compare say it)",
    )
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the ``paper`` subcommand; returns the exit status."""
    import gc

    from adaptarm.errors import ScenarioError
    from adaptarm.io import check_output_dir
    from adaptarm.paper import paper_scenarios

    from ._overrides import load_with_settings, parse_setting

    if args.duration is not None and not (args.duration > 0 and args.duration < float("inf")):
        raise ScenarioError(f"--duration must be positive and finite, got {args.duration}")
    if args.duration is not None and any(
        parse_setting(text).path == ("simulation", "duration") for text in args.set
    ):
        raise ScenarioError(
            "give the horizon by --duration or by --set simulation.duration, not both"
        )
    check_output_dir(args.out, "paper")
    scenarios, settings = load_with_settings(
        lambda edit: paper_scenarios(args.duration, edit=edit), args.set
    )
    # what is loaded so far (modules, the scenarios) and each run's compiled kernels live to
    # the end of the command: the garbage collector need not scan them again (nor the figure
    # workers, forked from here); a caller of main() gets its collector back as it was
    thawed = gc.get_freeze_count() == 0
    gc.freeze()
    try:
        metrics = _study(args, scenarios, settings)
    finally:
        if thawed:
            gc.unfreeze()
    a = metrics["runs"]["adaptive"]["rms_error"]
    b = metrics["runs"]["non_adaptive"]["rms_error"]
    print(f"adaptarm: RMS tracking error  adaptive {a}  non-adaptive {b} rad")
    print(f"adaptarm: wrote {args.out} (report.html, report.md, metrics.json, figures)")
    return 0


def _study(args, scenarios: dict, settings) -> dict:
    """Simulate the study, write its folder (figures drawn by a figure pool meanwhile) and
    return its metrics."""
    import gc

    from adaptarm.figure_pool import FigurePool, wait_all
    from adaptarm.io import output_folder
    from adaptarm.paper import run_paper, submit_figures, write_paper

    from ._progress import progress_bar

    plots = not args.no_plots
    fmt = getattr(args, "figure_format", "png")
    # the figure workers load Matplotlib while the runs are simulated, and draw each run's
    # figures (the adaptive run's animation first: the longest job) while the next is
    with FigurePool(enabled=plots) as pool, output_folder(args.out, "paper") as tmp:
        folder = Path(tmp)
        jobs: list = []  # every job ends before the folder is installed or removed
        submitted: dict = {}

        def draw(name: str, result) -> None:
            gc.freeze()  # (what the run loaded, Numba's compiled kernels above all)
            if not plots:
                return
            if name == "adaptive" and not args.no_animation:
                from adaptarm.animate import motion_of, render

                jobs.append(pool.submit(render, motion_of(result, name), folder / "animation.gif"))
            figures = submit_figures(folder, name, result, fmt=fmt, pool=pool)
            submitted.update(figures)
            jobs.extend(job for job, _ in figures.values())

        try:
            with progress_bar(args.quiet):
                results = run_paper(scenarios=scenarios, done=draw)
            metrics = write_paper(
                folder,
                results,
                plots=plots,
                pool=pool,
                fmt=fmt,
                settings=settings,
                submitted=submitted,
            )
        finally:
            wait_all(jobs)
        _report(folder, results, command=getattr(args, "command_line", None))
    return metrics


def _report(folder: Path, results: dict, *, command: str | None) -> None:
    """report.html (everything embedded, offline: the figures and animation.gif)."""
    from adaptarm.paper import PAPER_FIGURES
    from adaptarm.report_html import write_report

    captions = {fname: caption for fname, (_, _, caption) in PAPER_FIGURES.items()}
    captions.update(
        {
            "lyapunov.png": "Lyapunov function V(t) of Eq. (A1), adaptive run",
            "error_adaptive.png": "|e(t)|, adaptive",
            "error_non_adaptive.png": "|e(t)|, non-adaptive",
        }
    )
    write_report(folder, "paper", results=results, figures=captions, command=command)
