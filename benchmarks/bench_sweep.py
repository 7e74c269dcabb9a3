"""The sweep of examples/sweeps/paper.toml: Python cost per run around the compiled kernel, and
the whole ``adaptarm sweep`` process.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python benchmarks/bench_sweep.py [--chunk 500]
        [--repeat 3] [--process] [--runs 10000]

Rows: one worker's ``run_chunk`` of ``--chunk`` runs (fastest of ``--repeat``), split into the
compiled kernel (``simulate_batch``, timed around its call) and the rest (validating,
building and packing each run, its metric row); with ``--process`` also ``adaptarm sweep`` of
``--runs`` runs in a fresh process (wall time, CPU time and the largest resident set of the
process and its workers, from ``/usr/bin/time -v`` where there is one). The machine's load
average is printed with the table: the figures are only comparable at the same load.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / "examples" / "sweeps" / "paper.toml"
PY_TARGET_MS = 0.3
PROCESS_TARGET_S = 15.0


def chunk_payload(spec, a: int, b: int) -> dict:
    """The payload the sweep hands a worker for runs [a, b) (as ``sweep._run_sweep`` does)."""
    from adaptarm.scenario import load_scenario
    from adaptarm.sweep import draw_inputs

    model = load_scenario(spec.base).model()
    draws = [draw_inputs(spec, i) for i in range(a, b)]
    return dict(
        base=spec.base,
        seed_key=spec.seed_key,
        start=a,
        stop=b,
        seeds=[d[0] for d in draws],
        inputs=[d[1] for d in draws],
        input_columns=spec.input_columns,
        vary=[(v.key, list(v.shape)) for v in spec.vary],
        n=model.dof,
        p=model.n_parameters,
        law=spec.base["controller"]["law"],
    )


def bench_chunk(runs: int, repeat: int) -> list[tuple]:
    from adaptarm.simulation.compiled.engine import loop_module
    from adaptarm.sweep import load_sweep, run_chunk

    spec = load_sweep(SWEEP)
    payload = chunk_payload(spec, 0, runs)
    run_chunk(chunk_payload(spec, 0, 4))  # compiled code loaded, caches warm
    module = loop_module("adaptarm.models.kernels_two_link")
    kernel = module.simulate_batch
    spent: list[float] = []

    def timed(*args):
        t0 = time.perf_counter()
        out = kernel(*args)
        spent.append(time.perf_counter() - t0)
        return out

    timed.overloads, timed.py_func = kernel.overloads, kernel.py_func  # for first_call
    module.simulate_batch = timed
    try:
        best = None
        for _ in range(repeat):
            spent.clear()
            t0 = time.perf_counter()
            run_chunk(payload)
            total = time.perf_counter() - t0
            if best is None or total < best[0]:
                best = (total, sum(spent))
    finally:
        module.simulate_batch = kernel
    total, k = best
    ms = lambda x: f"{1e3 * x / runs:.3f} ms"  # noqa: E731
    return [
        (f"run_chunk of {runs} runs, per run", ms(total), ""),
        ("  compiled kernel", ms(k), ""),
        (
            "  Python around it (validate, build, pack, metric row)",
            ms(total - k),
            f"<= {PY_TARGET_MS} ms",
        ),
    ]


def bench_process(runs: int) -> list[tuple]:
    text = SWEEP.read_text().replace("runs = 10000", f"runs = {runs}")
    text = text.replace('base = "../paper.toml"', f'base = "{ROOT / "examples" / "paper.toml"}"')
    with tempfile.TemporaryDirectory() as tmp:
        sweep = Path(tmp) / "sweep.toml"
        sweep.write_text(text)
        cmd = [
            sys.executable,
            "-m",
            "adaptarm",
            "sweep",
            str(sweep),
            "--out",
            str(Path(tmp) / "out"),
            "--no-plots",
            "--no-progress",
        ]
        timer = shutil.which("time") or (
            "/usr/bin/time" if os.path.exists("/usr/bin/time") else None
        )
        t0 = time.perf_counter()
        res = subprocess.run(
            ([timer, "-v"] if timer else []) + cmd, capture_output=True, text=True, check=True
        )
        wall = time.perf_counter() - t0
    rows = [
        (
            f"adaptarm sweep, {runs} runs, {os.cpu_count()} workers, whole process",
            f"{wall:.1f} s",
            f"< {PROCESS_TARGET_S:.0f} s" if runs == 10000 else "",
        )
    ]
    if timer:
        cpu = sum(
            float(m) for m in re.findall(r"(?:User|System) time \(seconds\): ([\d.]+)", res.stderr)
        )
        rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", res.stderr)
        rows.append(("  CPU time (user + system, with the workers)", f"{cpu:.1f} s", ""))
        if rss:
            rows.append(("  largest resident set", f"{int(rss.group(1)) / 1024:.0f} MB", "< 1 GB"))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunk", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--process", action="store_true", help="also the whole adaptarm sweep")
    ap.add_argument("--runs", type=int, default=10000)
    args = ap.parse_args(argv)
    rows = bench_chunk(args.chunk, args.repeat)
    if args.process:
        rows += bench_process(args.runs)
    print("| measurement | value | target |")
    print("|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print(
        f"\nload average {' '.join(f'{x:.2f}' for x in os.getloadavg())}, "
        f"{os.cpu_count()} CPUs, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
