"""The standard comparison suite end to end: ``adaptarm compare --suite standard`` on 2 local
worker processes, wall and CPU time against its target (every law on every robot in
2.5 minutes), runs per robot.

    python benchmarks/bench_compare.py [--suite standard] [--workers 2] [--keep DIR]

One run (the suite is minutes long), in a fresh interpreter with the caller's environment;
the CPU time is that of the command and its worker processes (``RUSAGE_CHILDREN``), the
load average says how busy the machine was. Numba's cache should be warm (a first run after a
change of the compiled loop's sources compiles it once per kernel set).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 150.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="standard")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", default=None, help="write the output here (kept)")
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="adaptarm-bench-compare-")
    out = Path(args.keep) if args.keep else Path(tmp) / "out"
    cmd = [
        sys.executable,
        "-m",
        "adaptarm",
        "compare",
        "--suite",
        args.suite,
        "--out",
        str(out),
        "--workers",
        str(args.workers),
        "--no-progress",
    ]
    try:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        summary = json.loads((out / "summary.json").read_text())
        import pyarrow.parquet as pq

        robots = pq.read_table(out / "runs.parquet")["robot"].to_pylist()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load = os.getloadavg()[0]
    rows = [
        ("standard suite, wall", f"{wall:.1f} s", f"< {TARGET_S:.0f} s on 2 cores"),
        ("standard suite, CPU (all processes)", f"{cpu:.1f} s", ""),
        ("runs (failed)", f"{summary['runs']} ({summary['failed']})", ""),
        *((f"  runs on {r}", str(robots.count(r)), "") for r in dict.fromkeys(robots)),
        ("load average (1 min) at the end", f"{load:.1f}", ""),
    ]
    w = max(len(r[0]) for r in rows)
    print(f"| {'benchmark':<{w}} | {'value':>10} | target")
    print(f"|{'-' * (w + 2)}|{'-' * 12}|-------")
    for name, val, target in rows:
        print(f"| {name:<{w}} | {val:>10} | {target}")
    return 0 if wall < TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
