"""``adaptarm run SCENARIO.toml --out DIR``: one scenario, its metrics, time series and figures."""

from __future__ import annotations

from pathlib import Path


def add_parser(sub) -> None:
    """Register the ``run`` subcommand."""
    p = sub.add_parser("run", help="run one scenario file", description=__doc__)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True, help="output folder (replaced atomically)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar (shown on a terminal for runs longer than 2 s)")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the ``run`` subcommand; returns the exit status."""
    import adaptarm
    from adaptarm.figure_pool import FigurePool
    from adaptarm.io import check_output_dir, output_folder
    from adaptarm.scenario import torque_limit_of

    from ._outputs import write_run
    from ._progress import progress_bar

    check_output_dir(args.out, "run")
    scn = adaptarm.load_scenario(args.scenario)
    # the figure workers load Matplotlib while the run is simulated
    with FigurePool(enabled=not args.no_plots) as pool:
        with progress_bar(args.quiet):
            result = adaptarm.simulate(scn)
        with output_folder(args.out, "run") as tmp:
            write_run(Path(tmp), result, plots=not args.no_plots,
                      torque_limit=torque_limit_of(scn), pool=pool,
                      fmt=getattr(args, "figure_format", "png"))
            _report(Path(tmp), getattr(args, "command_line", None))
    print(f"adaptarm: wrote {args.out}")
    return 0


def _report(folder: Path, command: str | None) -> None:
    """report.html: figures, metrics, scenario and gains of the run, in one offline file."""
    from adaptarm.report_html import write_report

    write_report(folder, "run", command=command)
