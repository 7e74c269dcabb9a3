"""``adaptarm compare SUITE.toml --out DIR`` (or ``--suite standard``): control laws x robots x
conditions x seeds; DIR/runs.parquet (every run), ranking.parquet (laws ranked per robot and
condition), summary.json, report.md, report.html and figures."""

from __future__ import annotations

from ._overrides import add_set_option
from ._study import add_study_options


def add_parser(sub) -> None:
    """Register ``adaptarm compare``."""
    p = sub.add_parser(
        "compare",
        help="compare control laws over robots, conditions and seeds",
        description=__doc__,
    )
    p.add_argument("suite_file", nargs="?", metavar="SUITE.toml", help="suite TOML file")
    p.add_argument(
        "--suite",
        default=None,
        metavar="NAME",
        help="a built-in suite instead of a file (e.g. 'standard')",
    )
    p.add_argument("--out", required=True, help="output folder")
    add_set_option(
        p, "KEY is a key of the suite file's tables: --set seeds=5, --set laws.adaptive.gamma=2.0"
    )
    add_study_options(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run or resume the comparison of ``args.suite_file`` or ``--suite`` into ``args.out``."""
    import sys

    from adaptarm.backends import make_backend
    from adaptarm.compare import CompareError, run_compare, suite_path

    from ._overrides import load_with_settings

    if (args.suite_file is None) == (args.suite is None):
        raise CompareError("give either a suite file or --suite NAME (e.g. --suite standard)")
    path = args.suite_file if args.suite is None else suite_path(args.suite)
    spec, _ = load_with_settings(lambda edit: _load(path, edit), args.set)
    backend = make_backend(
        args.backend, workers=args.workers, scheduler=args.scheduler, timeout=args.connect_timeout
    )
    try:
        res = run_compare(
            spec,
            args.out,
            backend=backend,
            resume=args.resume,
            progress=not args.no_progress,
            plots=not args.no_plots,
            command=getattr(args, "command_line", None),
            fmt=getattr(args, "figure_format", "png"),
        )
    except KeyboardInterrupt:
        from pathlib import Path

        if (Path(args.out).expanduser() / "chunks").is_dir():
            print(
                f"adaptarm: compare interrupted; finished chunks are kept in {args.out}/chunks, "
                f"rerun with --resume to finish",
                file=sys.stderr,
            )
        raise
    print(
        f"adaptarm: wrote {res.out} ({res.runs} runs: {res.ran} run now, {res.reused} "
        f"resumed, {res.failed} failed)"
    )
    return 0


def _load(path: str, edit):
    """The suite file at ``path`` (its tables passed through ``edit`` where given), validated
    as :func:`adaptarm.compare.load_suite` validates the file."""
    from adaptarm.compare import load_suite
    from adaptarm.scenario import read_toml

    if edit is None:
        return load_suite(path)
    return load_suite(edit(read_toml(path, what="suite file")), source=path)
