"""``adaptarm run SCENARIO.toml --out DIR``: one scenario, its metrics, time series and figures.

metrics.json and report.html also give the metrics before and after each change of the plant
(a payload, a step or ramp of the input scaling A) and the recovery time after it, as
``adaptarm compare`` measures them; timeseries.csv holds every signal, z, P_hat, the true
parameters and the target M(A_hat A^-1) P over time."""

from __future__ import annotations

from pathlib import Path

from ._overrides import add_set_option
from ._study import RECOVERY_THRESHOLD


def add_parser(sub) -> None:
    """Register the ``run`` subcommand."""
    p = sub.add_parser("run", help="run one scenario file", description=__doc__)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True, help="output folder (replaced atomically)")
    add_set_option(
        p,
        "KEY is a key of the scenario file: --set controller.gamma=2.0, "
        "--set 'controller.K=[10, 10]'",
    )
    p.add_argument(
        "--recovery-threshold",
        type=float,
        default=RECOVERY_THRESHOLD,
        metavar="RAD",
        help="bound on |e| of the recovery time after a payload change or a step of "
        f"A (default {RECOVERY_THRESHOLD:g} rad, as adaptarm compare)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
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
    """Run the ``run`` subcommand; returns the exit status."""
    import math

    import adaptarm
    from adaptarm.errors import ScenarioError
    from adaptarm.figure_pool import FigurePool
    from adaptarm.io import check_output_dir, output_folder
    from adaptarm.scenario import torque_limit_of

    from ._outputs import write_run
    from ._overrides import load_with_settings
    from ._progress import progress_bar

    if not (args.recovery_threshold > 0 and math.isfinite(args.recovery_threshold)):
        raise ScenarioError(
            f"--recovery-threshold must be positive and finite (rad), got "
            f"{args.recovery_threshold:g}"
        )
    check_output_dir(args.out, "run")
    scn, settings = load_with_settings(lambda edit: _load(args.scenario, edit), args.set)
    # the figure workers load Matplotlib while the run is simulated
    with FigurePool(enabled=not args.no_plots) as pool:
        with progress_bar(args.quiet):
            result = adaptarm.simulate(scn)
        with output_folder(args.out, "run") as tmp:
            write_run(
                Path(tmp),
                result,
                plots=not args.no_plots,
                torque_limit=torque_limit_of(scn),
                settings=settings,
                recovery_threshold=args.recovery_threshold,
                pool=pool,
                fmt=getattr(args, "figure_format", "png"),
            )
            _report(Path(tmp), getattr(args, "command_line", None))
    print(f"adaptarm: wrote {args.out}")
    return 0


def _load(path: str, edit):
    """The scenario file at ``path``, validated after ``edit`` (the ``--set`` changes) where
    given: exactly :func:`adaptarm.load_scenario` of a file holding the changed tables."""
    from adaptarm.scenario import load_scenario, read_toml, validate

    if edit is None:
        return load_scenario(path)
    return validate(edit(read_toml(path, "scenario file")), source=path)


def _report(folder: Path, command: str | None) -> None:
    """report.html: figures, metrics, scenario and gains of the run, in one offline file."""
    from adaptarm.report_html import write_report

    write_report(folder, "run", command=command)
