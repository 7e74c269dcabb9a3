"""Numba's live-variable map and SSA reconstruction as adaptarm computes them
(adaptarm.jit.ir_analyses): the same answers as Numba's own, on the IR of adaptarm's kernels
inlined into one another as the compiled loop inlines them, and the same compiled arithmetic."""

from __future__ import annotations

import copy
from collections import defaultdict

import numba
import numpy as np
import pytest
from numba.core import analysis, ssa

from adaptarm.jit import ir_analyses
from adaptarm.plants import dynamics


@numba.njit(inline="always")
def _spd(D, b, L, out):
    return dynamics.spd_solve_jit(D, b, L, out)


@numba.njit(inline="always")
def _redefined(x, out):
    # variables assigned on several paths and in loops: what SSA reconstruction renames
    acc = 0.0
    k = 0
    for i in range(x.shape[0]):
        v = x[i]
        if v > 0.5:
            acc = acc + v * v
            k = k + 1
        elif v < -0.5:
            acc = acc - 2.0 * v
        else:
            v = v / 3.0
            acc = acc + v
        out[i] = acc
    while k > 0:
        acc = 0.5 * acc
        k = k - 1
    return acc


def _caller(x, out, D, b, L, y):
    ok = _spd(D, b, L, y)
    a = _redefined(x, out)
    return a + _redefined(out, out) + (1.0 if ok else 0.0)


def _compiled_with_both(monkeypatch):
    """Compile :func:`_caller` anew (its callees inlined, as the loop inlines its kernels),
    each live map and SSA reconstruction Numba asks for computed both ways: the inputs and the
    two answers of every call."""
    live, ssa_runs = [], []
    mine_live, mine_ssa = analysis.compute_live_map, ssa._run_ssa
    mine_rewrite = ssa._run_block_rewrite

    def both_live(cfg, blocks, use, defs):
        own = mine_live.__wrapped__(cfg, blocks, use, defs)
        got = mine_live(cfg, blocks, use, defs)
        live.append(((cfg, dict(blocks), use, defs), own, got))
        return got

    def both_ssa(blocks):
        twin = copy.deepcopy(blocks)  # (its own scope: the same fresh names are made again)
        ssa._run_block_rewrite = mine_rewrite.__wrapped__
        try:
            own = mine_ssa.__wrapped__(twin)
        finally:
            ssa._run_block_rewrite = mine_rewrite
        got = mine_ssa(blocks)
        ssa_runs.append((own, got))
        return got

    with monkeypatch.context() as m:
        m.setattr(analysis, "compute_live_map", both_live)
        m.setattr(numba.core.ir_utils, "compute_live_map", both_live)
        m.setattr(ssa, "_run_ssa", both_ssa)
        numba.njit(_caller)(*_inputs())
    return live, ssa_runs


def _inputs():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(3, 3))
    return (
        rng.uniform(-1.0, 1.0, 9),
        np.empty(9),
        M @ M.T + 3.0 * np.eye(3),
        rng.normal(size=3),
        np.empty((3, 3)),
        np.empty(3),
    )


def _numba_live_map(cfg, blocks, var_use_map, var_def_map, visits):
    """Numba's own fixed points, as sets, over the blocks ``visits`` names (the entry's
    reached blocks in topological order, as Numba 0.68 has it; every block, as 0.59-0.66)."""
    order = list(cfg.topo_order()) if visits == "reached" else list(blocks)
    reach = defaultdict(set)
    for _ in range(len(blocks) + 1):
        for label in order:
            reach[label] |= var_def_map[label] | var_use_map[label]
            for s, _d in cfg.successors(label):
                reach[s] |= reach[label]
    live = {label: set(var_use_map[label]) for label in blocks}
    for _ in range(len(blocks) + 1):
        for label in reversed(order):
            for p, _d in cfg.predecessors(label):
                live[p] |= (live[label] & reach[p]) - var_def_map[p]
    return live


def test_installed_exactly_where_numba_has_the_analyses_it_replaces():
    expected = all(
        ir_analyses._digest(obj) in ir_analyses._KNOWN[name]
        for name, obj in [
            (
                "analysis.compute_live_map",
                getattr(analysis.compute_live_map, "__wrapped__", analysis.compute_live_map),
            ),
            ("ssa._run_ssa", getattr(ssa._run_ssa, "__wrapped__", ssa._run_ssa)),
            ("ssa._FixSSAVars", ssa._FixSSAVars),
            ("ssa._FreshVarHandler", ssa._FreshVarHandler),
        ]
    )
    assert ir_analyses.install() is expected


def test_the_live_maps_and_ssa_forms_are_numbas_on_inlined_kernels(monkeypatch):
    if not ir_analyses.install():
        pytest.skip("this Numba's analyses are not the ones adaptarm's replace")
    live, ssa_runs = _compiled_with_both(monkeypatch)
    assert len(live) >= 10 and len(ssa_runs) >= 1
    for _args, own, got in live:
        assert got == own and list(got) == list(own)
    largest = max(live, key=lambda c: len(c[0][1]))
    cfg, blocks, use, defs = largest[0]
    assert len(blocks) > 20 and any(largest[1].values())
    # both Numbas' fixed points, restated on sets, over the same inputs
    for visits in ("reached", "all"):
        got = ir_analyses.compute_live_map(cfg, blocks, use, defs, visits=visits)
        assert got == _numba_live_map(cfg, blocks, use, defs, visits)
    renamed = 0
    for own, got in ssa_runs:
        assert list(got) == list(own)
        assert _dump(got) == _dump(own)
        renamed += sum("phi" in s for b in _dump(own).values() for s in b)
    assert renamed >= 3  # (variables defined on several paths: phi nodes were made)


def _dump(blocks):
    return {label: [str(s) for s in b.body] for label, b in blocks.items()}


def test_the_same_compiled_arithmetic_with_numbas_own_analyses(monkeypatch):
    if not ir_analyses.install():
        pytest.skip("this Numba's analyses are not the ones adaptarm's replace")

    def run(fn):
        x, out, D, b, L, y = _inputs()
        return fn(x, out, D, b, L, y), out, y

    got = run(numba.njit(_caller))
    with monkeypatch.context() as m:
        m.setattr(analysis, "compute_live_map", analysis.compute_live_map.__wrapped__)
        m.setattr(numba.core.ir_utils, "compute_live_map", analysis.compute_live_map)
        m.setattr(ssa, "_run_ssa", ssa._run_ssa.__wrapped__)
        m.setattr(ssa, "_run_block_rewrite", ssa._run_block_rewrite.__wrapped__)
        own = run(numba.njit(_caller))
    expect = run(_caller_python)
    assert got[0] == own[0] == expect[0]
    for g, o, e in zip(got[1:], own[1:], expect[1:], strict=True):
        np.testing.assert_array_equal(g, o)
        np.testing.assert_array_equal(g, e)


def _caller_python(x, out, D, b, L, y):
    ok = dynamics.spd_solve(D, b, L, y)
    a = _redefined.py_func(x, out)
    return a + _redefined.py_func(out, out) + (1.0 if ok else 0.0)
