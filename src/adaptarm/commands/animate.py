"""``adaptarm animate RUN_DIR [--speed X] [--out FILE]``: the arm's motion with the desired
motion as a ghost, from a run folder's timeseries.csv and scenario.json (GIF, or MP4 where
ffmpeg is installed); a report.html in the folder is rewritten with the animation embedded."""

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
    """Write the animation; refresh RUN_DIR/report.html when the animation goes beside it."""
    from pathlib import Path

    from adaptarm.animate import animate_folder
    from adaptarm.report_html import ANIMATION, REPORT, refresh_animation

    folder = Path(args.run_dir)
    target = Path(args.out) if args.out is not None else folder / ANIMATION
    embed = target.name == ANIMATION and (folder / REPORT).exists()
    if _own_output(folder) and target.parent.resolve() == folder.resolve():
        # into an adaptarm output: installed and recorded in its manifest, so it stays adaptarm's
        import shutil

        from adaptarm.io import add_to_output

        with add_to_output(folder) as own, own.staged() as stage:
            info = animate_folder(folder, out=stage / target.name, speed=args.speed,
                                  run=args.run)
            if embed:
                shutil.copyfile(folder / REPORT, stage / REPORT)
                refresh_animation(stage)
        out = target
    else:
        info = animate_folder(folder, out=args.out, speed=args.speed, run=args.run)
        out = Path(info["file"])
        embed = out.resolve() == (folder / ANIMATION).resolve() and (folder / REPORT).exists()
        if embed:
            refresh_animation(folder)
    print(f"adaptarm: wrote {out} ({info['frames']} frames at {info['fps']} fps, "
          f"{info['speed']:.3g}x real time)")
    if embed:
        print(f"adaptarm: embedded it in {folder / REPORT}")
    return 0


def _own_output(folder) -> bool:
    """Whether ``folder`` is an adaptarm output (it has a manifest)."""
    from adaptarm.io import Manifest

    return Manifest.read(folder) is not None
