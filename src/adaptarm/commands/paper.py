"""``adaptarm paper --out DIR``: reproduce the paper's Section 4 (non-adaptive and adaptive runs
of the two-link arm with A = 0.6 I, A_hat = I): figures 1-7, V(t), metrics.json and report.md."""

from __future__ import annotations

from pathlib import Path


def add_parser(sub) -> None:
    """Register the ``paper`` subcommand."""
    p = sub.add_parser("paper", help="reproduce the paper's Section 4 study", description=__doc__)
    p.add_argument("--out", default="paper-out", help="output folder (default: paper-out)")
    p.add_argument("--duration", type=float, default=None, help="horizon in s (default 5)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the ``paper`` subcommand; returns the exit status."""
    from adaptarm.errors import ScenarioError
    from adaptarm.io import check_output_dir, output_folder
    from adaptarm.paper import run_paper, write_paper

    if args.duration is not None and not (args.duration > 0 and args.duration < float("inf")):
        raise ScenarioError(f"--duration must be positive and finite, got {args.duration}")
    check_output_dir(args.out, "paper")
    results = run_paper(args.duration)
    with output_folder(args.out, "paper") as tmp:
        metrics = write_paper(Path(tmp), results, plots=not args.no_plots)
    a = metrics["runs"]["adaptive"]["rms_error"]
    b = metrics["runs"]["non_adaptive"]["rms_error"]
    print(f"adaptarm: RMS tracking error  adaptive {a}  non-adaptive {b} rad")
    print(f"adaptarm: wrote {args.out} (report.md, metrics.json, figures)")
    return 0
