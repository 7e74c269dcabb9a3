"""``adaptarm sweep SWEEP.toml --out DIR``: many runs of a base scenario with numbers drawn from
distributions or grids; one row per run in DIR/runs.parquet, summary.json and figures."""

from __future__ import annotations

from ._overrides import add_set_option
from ._study import add_study_options


def add_parser(sub) -> None:
    """Register ``adaptarm sweep``."""
    p = sub.add_parser(
        "sweep", help="Monte Carlo / grid study over scenario numbers", description=__doc__
    )
    p.add_argument("sweep", help="sweep TOML file")
    p.add_argument("--out", required=True, help="output folder")
    add_set_option(
        p,
        "a scenario key changes the base scenario as the sweep's [set] does "
        "(over the file's own [set]): --set controller.gamma=2.0; any other key "
        "the sweep file's tables: --set runs=100",
    )
    add_study_options(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run or resume the sweep of ``args.sweep`` into ``args.out``."""
    import sys

    from adaptarm.backends import make_backend
    from adaptarm.sweep import run_sweep

    from ._overrides import load_with_settings

    spec, _ = load_with_settings(lambda edit: _load(args.sweep, edit), args.set, route=_route)
    backend = make_backend(
        args.backend, workers=args.workers, scheduler=args.scheduler, timeout=args.connect_timeout
    )
    try:
        res = run_sweep(
            spec,
            args.out,
            backend=backend,
            resume=args.resume,
            progress=not args.no_progress,
            plots=not args.no_plots,
            fmt=getattr(args, "figure_format", "png"),
        )
    except KeyboardInterrupt:
        from pathlib import Path

        if (Path(args.out).expanduser() / "chunks").is_dir():
            print(
                f"adaptarm: sweep interrupted; finished chunks are kept in {args.out}/chunks, "
                f"rerun with --resume to finish",
                file=sys.stderr,
            )
        else:
            print(
                "adaptarm: sweep interrupted before a chunk finished; nothing was written",
                file=sys.stderr,
            )
        raise
    from pathlib import Path

    from adaptarm.io import add_to_output
    from adaptarm.report_html import REPORT, sweep_report

    with add_to_output(res.out) as folder:  # report.html, recorded in the sweep's manifest
        text = sweep_report(res.out, command=getattr(args, "command_line", None))
        folder.write_with(REPORT, lambda p: Path(p).write_text(text))
    print(
        f"adaptarm: wrote {res.out} ({res.runs} runs: {res.ran} run now, {res.reused} "
        f"resumed, {res.failed} failed)"
    )
    return 0


def _route(path: tuple[str, ...]) -> tuple[str, ...]:
    """Where a ``--set`` key goes in a sweep file: a key of a scenario section into the
    sweep's ``[set]`` table (a fixed change of the base scenario), any other as it is."""
    from adaptarm.scenario import SECTIONS

    return ("set", ".".join(path)) if len(path) > 1 and path[0] in SECTIONS else path


def _load(path: str, edit):
    """The sweep file at ``path`` (its tables passed through ``edit`` where given), validated
    as :func:`adaptarm.sweep.load_sweep` validates the file."""
    from adaptarm.scenario import read_toml
    from adaptarm.sweep import load_sweep

    if edit is None:
        return load_sweep(path)
    return load_sweep(edit(read_toml(path, "sweep file")), source=path)
