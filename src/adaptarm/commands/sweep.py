"""``adaptarm sweep SWEEP.toml --out DIR``: many runs of a base scenario with numbers drawn from
distributions or grids; one row per run in DIR/runs.parquet, summary.json and figures."""

from __future__ import annotations

from ._study import add_study_options


def add_parser(sub) -> None:
    """Register ``adaptarm sweep``."""
    p = sub.add_parser("sweep", help="Monte Carlo / grid study over scenario numbers",
                       description=__doc__)
    p.add_argument("sweep", help="sweep TOML file")
    p.add_argument("--out", required=True, help="output folder")
    add_study_options(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run or resume the sweep of ``args.sweep`` into ``args.out``."""
    import sys

    from adaptarm.backends import make_backend
    from adaptarm.sweep import load_sweep, run_sweep

    spec = load_sweep(args.sweep)
    backend = make_backend(args.backend, workers=args.workers, scheduler=args.scheduler,
                           timeout=args.connect_timeout)
    try:
        res = run_sweep(spec, args.out, backend=backend, resume=args.resume,
                        progress=not args.no_progress, plots=not args.no_plots,
                        fmt=getattr(args, "figure_format", "png"))
    except KeyboardInterrupt:
        from pathlib import Path

        if (Path(args.out).expanduser() / "chunks").is_dir():
            print(f"adaptarm: sweep interrupted; finished chunks are kept in {args.out}/chunks, "
                  f"rerun with --resume to finish", file=sys.stderr)
        else:
            print("adaptarm: sweep interrupted before a chunk finished; nothing was written",
                  file=sys.stderr)
        raise
    from pathlib import Path

    from adaptarm.io import add_to_output
    from adaptarm.report_html import REPORT, sweep_report

    with add_to_output(res.out) as folder:  # report.html, recorded in the sweep's manifest
        text = sweep_report(res.out, command=getattr(args, "command_line", None))
        folder.write_with(REPORT, lambda p: Path(p).write_text(text))
    print(f"adaptarm: wrote {res.out} ({res.runs} runs: {res.ran} run now, {res.reused} "
          f"resumed, {res.failed} failed)")
    return 0
