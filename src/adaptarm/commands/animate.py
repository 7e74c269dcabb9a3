"""``adaptarm animate RUN_DIR [--speed X] [--out FILE]``: the arm's motion with the desired
motion as a ghost, from a run folder's timeseries.csv and scenario.json (GIF, or MP4 where
ffmpeg is installed). Into an adaptarm output folder it is recorded in that folder's manifest
(the run's own report.html gets it embedded); anywhere else FILE must be new (nothing is
overwritten)."""

from __future__ import annotations


def add_parser(sub) -> None:
    """Register ``adaptarm animate``."""
    p = sub.add_parser("animate", help="animate a run folder (GIF or MP4)", description=__doc__)
    p.add_argument("run_dir", metavar="RUN_DIR", help="output folder of adaptarm run or paper")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per second of animation (default 1: real time)")
    p.add_argument("--out", default=None,
                   help="animation file, .gif or .mp4 (default RUN_DIR/animation.gif)")
    p.add_argument("--run", default=None,
                   help="which run of a paper folder (adaptive or non_adaptive; default adaptive)")
    p.set_defaults(func=main)


def main(args) -> int:
    """Write the animation (the output rule of :func:`adaptarm.animate.animate_folder`)."""
    from pathlib import Path

    from adaptarm.animate import animate_folder
    from adaptarm.report_html import REPORT

    info = animate_folder(args.run_dir, out=args.out, speed=args.speed, run=args.run)
    print(f"adaptarm: wrote {info['file']} ({info['frames']} frames at {info['fps']} fps, "
          f"{info['speed']:.3g}x real time)")
    if info["embedded"]:
        print(f"adaptarm: embedded it in {Path(args.run_dir) / REPORT}")
    return 0
