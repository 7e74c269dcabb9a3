"""Start-up time of the command line and the package: whole process, wall time, median of runs.

    python benchmarks/startup.py [--runs 9]

Each command runs in a fresh interpreter (``python -m adaptarm ...``, ``python -c "import
adaptarm"``) with the environment of the caller; the table gives the median, the fastest and
the slowest run against the 0.3 s target.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

TARGET_S = 0.3

COMMANDS = {
    "adaptarm --help": [sys.executable, "-m", "adaptarm", "--help"],
    "adaptarm robots": [sys.executable, "-m", "adaptarm", "robots"],
    "import adaptarm": [sys.executable, "-c", "import adaptarm"],
    "(python -c pass, floor)": [sys.executable, "-c", "pass"],
}


def wall_times(cmd: list[str], runs: int) -> list[float]:
    """Wall times of ``runs`` runs of ``cmd`` (one warm-up run first, not counted)."""
    subprocess.run(cmd, check=True, capture_output=True)
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        out.append(time.perf_counter() - t0)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=9)
    args = ap.parse_args(argv)
    print(f"| command (whole process, {args.runs} runs) | median | min | max | target |")
    print("|---|---|---|---|---|")
    for label, cmd in COMMANDS.items():
        ts = wall_times(cmd, args.runs)
        target = "" if label.startswith("(") else f"< {TARGET_S} s"
        print(
            f"| `{label}` | {statistics.median(ts):.3f} s | {min(ts):.3f} s | {max(ts):.3f} s "
            f"| {target} |"
        )
    print(f"\nmachine: {os.cpu_count()} CPUs, python {sys.version.split()[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
