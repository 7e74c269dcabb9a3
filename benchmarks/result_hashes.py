"""Fingerprints of adaptarm's Results, to show that a change of structure changes no number.

Runs every example scenario (as configured, and shortened to 0.3 s on the Python sampled loop
and on the compiled loop) and every case of the engine-agreement matrix of
``tests/test_engines_agree.py`` (both sampled engines), and prints one SHA-256 per Result over
the bytes of every array field, the metrics and the extra entries. With ``--write FILE`` the
table is stored as JSON; with ``--check FILE`` it is compared with a stored one, the cases that
differ are listed with the largest relative difference of each field that changed (exit status 1
if any differs).

Bit-identity holds on one machine and one set of library versions: compare tables made on the
same machine.

    PYTHONPATH=src python benchmarks/result_hashes.py --write /tmp/before.json
    ... change the code ...
    PYTHONPATH=src python benchmarks/result_hashes.py --check /tmp/before.json
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def _arrays(res) -> dict[str, np.ndarray]:
    """Every array a Result holds: its array fields, then its metrics and extra, flattened."""
    from adaptarm.batch import flatten_metrics

    out = {}
    for f in dataclasses.fields(res):
        v = getattr(res, f.name)
        if isinstance(v, np.ndarray):
            out[f.name] = np.ascontiguousarray(v)
    for k, v in sorted(flatten_metrics(res.metrics()).items()):
        if not isinstance(v, str):
            out[f"metrics.{k}"] = np.atleast_1d(np.asarray(v, float))
    for k in sorted(res.extra):
        v = res.extra[k]
        try:
            a = np.asarray(v, float)
        except (TypeError, ValueError):
            continue
        out[f"extra.{k}"] = np.ascontiguousarray(np.atleast_1d(a))
    return out


def fingerprint(res) -> tuple[str, dict[str, list]]:
    """(SHA-256 over every array's name, shape and bytes, the arrays as lists for --check)."""
    h = hashlib.sha256()
    arrays = _arrays(res)
    for name, a in arrays.items():
        h.update(name.encode())
        h.update(str(a.shape).encode())
        h.update(a.astype(float).tobytes())
    return h.hexdigest(), arrays


def _cases():
    """(name, function returning a Result) for every case."""
    import adaptarm
    from adaptarm.scenario import read_toml
    from adaptarm.simulation.compiled.engine import simulate_compiled
    from adaptarm.simulation.sampled import simulate_sampled
    from test_engines_agree import MATRIX, _analytic_examples, _case, _short

    for path in sorted((ROOT / "examples").glob("*.toml")):
        yield f"example:{path.stem}", (lambda p=path: adaptarm.simulate(p))
    for path in _analytic_examples():
        raw = _short(read_toml(path), 0.3)
        for engine in ("python", "compiled"):
            scn = dict(raw, simulation=dict(raw["simulation"], engine=engine))
            yield f"short:{path.stem}:{engine}", (lambda s=scn: adaptarm.simulate(s))
    for case in MATRIX:

        def run(case=case, engine=None):
            plant, ctrl, traj = _case(*case)
            kw = dict(
                duration=0.3,
                rate_hz=1000.0,
                output_dt=2e-3,
                substeps=2,
                initial_q=np.full(plant.dof, 0.1),
                true_model=plant.model,
            )
            return (simulate_compiled if engine == "compiled" else simulate_sampled)(
                plant, ctrl, traj, **kw
            )

        for engine in ("python", "compiled"):
            yield f"matrix:{'-'.join(case)}:{engine}", (lambda r=run, e=engine: r(engine=e))


def table(only: str | None = None) -> tuple[dict[str, str], dict[str, dict]]:
    hashes, arrays = {}, {}
    for name, run in _cases():
        if only and only not in name:
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = run()
        except Exception as exc:  # a case that fails is recorded as its error
            hashes[name] = f"error: {type(exc).__name__}: {exc}"
            continue
        hashes[name], arrays[name] = fingerprint(res)
    return hashes, arrays


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", metavar="FILE", help="store the table (JSON)")
    ap.add_argument("--check", metavar="FILE", help="compare with a stored table")
    ap.add_argument("--only", metavar="TEXT", help="only the cases whose name contains TEXT")
    args = ap.parse_args(argv)
    hashes, arrays = table(args.only)
    if args.write:
        data = {
            "hashes": hashes,
            "arrays": {
                c: {k: np.asarray(v).tolist() for k, v in a.items()} for c, a in arrays.items()
            },
        }
        Path(args.write).write_text(json.dumps(data))
    if not args.check:
        for name, h in hashes.items():
            print(f"{h[:16] if not h.startswith('error') else h}  {name}")
        return 0
    stored = json.loads(Path(args.check).read_text())
    bad = 0
    for name, h in hashes.items():
        old = stored["hashes"].get(name)
        if old is None:
            print(f"new      {name}")
            continue
        if old == h:
            print(f"same     {name}")
            continue
        bad += 1
        print(f"DIFFERS  {name}")
        for k, a in arrays.get(name, {}).items():
            b = np.asarray(stored["arrays"].get(name, {}).get(k, np.nan), float)
            if b.shape != a.shape:
                print(f"         {k}: shape {b.shape} -> {a.shape}")
            elif not np.array_equal(a, b, equal_nan=True):
                scale = max(1.0, float(np.nanmax(np.abs(b), initial=0.0)))
                d = float(np.nanmax(np.abs(a - b), initial=0.0)) / scale
                print(f"         {k}: largest difference {d:.3g} relative")
    missing = sorted(set(stored["hashes"]) - set(hashes))
    for name in missing if not args.only else []:
        print(f"missing  {name}")
    print(f"{len(hashes) - bad} same or new, {bad} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
