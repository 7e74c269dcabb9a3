"""``adaptarm animate RUN_DIR [--speed X] [--out FILE]``: the arm's motion with the desired
motion as a ghost, from a run folder's timeseries.csv and scenario.json (GIF, or MP4 where
ffmpeg is installed).

Without --out (or with --out RUN_DIR/animation.gif) it writes RUN_DIR/animation.gif and
embeds it in RUN_DIR/report.html, where RUN_DIR is an adaptarm output folder that has one.
That is the only case in which a report.html is rewritten: with --out anywhere else (another name or
an .mp4 in RUN_DIR, a subfolder, another folder) only FILE is written, and RUN_DIR/report.html
(or any other folder's) is left as it is. FILE inside an adaptarm output folder (RUN_DIR or
another) is recorded in that folder's manifest and may replace only an animation adaptarm
recorded there; anywhere else FILE must be new (nothing is overwritten).
"""

from __future__ import annotations


def add_parser(sub) -> None:
    """Register ``adaptarm animate``."""
    import argparse

    p = sub.add_parser(
        "animate",
        help="animate a run folder (GIF or MP4)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="output folder of adaptarm run or paper")
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulated seconds per second of animation (default 1: real time)",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="FILE",
        help="animation file, .gif or .mp4 (default RUN_DIR/animation.gif, the only "
        "one embedded in RUN_DIR/report.html; any other FILE leaves every "
        "report.html unchanged)",
    )
    p.add_argument(
        "--run",
        default=None,
        help="which run of a paper folder (adaptive or non_adaptive; default adaptive)",
    )
    p.set_defaults(func=main)


def main(args) -> int:
    """Write the animation (the output rule of :func:`adaptarm.animate.animate_folder`)."""
    from pathlib import Path

    from adaptarm.animate import animate_folder
    from adaptarm.report_html import ANIMATION, REPORT

    info = animate_folder(args.run_dir, out=args.out, speed=args.speed, run=args.run)
    print(
        f"adaptarm: wrote {info['file']} ({info['frames']} frames at {info['fps']} fps, "
        f"{info['speed']:.3g}x real time)"
    )
    report = Path(args.run_dir) / REPORT
    if info["embedded"]:
        print(f"adaptarm: embedded it in {report}")
    elif report.exists():
        print(
            f"adaptarm: {report} is unchanged (it embeds only "
            f"{Path(args.run_dir) / ANIMATION}, the default --out)"
        )
    return 0
