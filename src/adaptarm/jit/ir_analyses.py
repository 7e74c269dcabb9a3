"""Two of Numba's IR analyses at a fraction of their cost, with the same answers.

adaptarm's compiled loop is one function of kernels inlined several levels deep: thousands of
blocks and variables. Two analyses that Numba repeats over the whole function cost time in
proportion to (blocks x variables) at every repetition:

- **Live variables** (``numba.core.analysis.compute_live_map``), which Numba's post-processor
  recomputes after each inlining (some 500 times for one loop): two fixed points over Python
  sets of variable names, the definitions reaching each block, then the variables live at its
  entry. :func:`compute_live_map` computes the same least fixed points with each set held as
  the bits of one Python integer (a union of two sets is then one operation on machine words),
  and returns the same sets: 4.7 s of a cold compile of ``examples/real_robot.toml``'s loop
  became 0.3 s.
- **SSA reconstruction** (``numba.core.ssa``): for each variable defined more than once it
  rewrites every block twice (fresh names for the definitions, then the reaching definition
  at each use), calling its handler on every statement. Its handlers return a statement that
  does not name the variable unchanged and do nothing else, so :func:`_run_block_rewrite` gives
  the blocks that do not name it to the rewrite as they are, without the handler: the same
  statements, in the same order, the same new names (created only where the variable is
  named, in the same order).

:func:`install` puts both in place once per process, only where Numba's functions are exactly
the ones this was written for (their sources' digests below); with any other Numba it does
nothing, and compiling takes as long as Numba's own analyses take. ``ADAPTARM_IR_ANALYSES=0``
turns it off. The compiled code is the same either way: ``tests/test_ir_analyses.py`` runs both
analyses, Numba's and these, at every call of a compile of kernels inlined into one another and
compares their answers, and the compiled arithmetic; ``benchmarks/result_hashes.py`` compares
every Result with a table written without them.
"""

from __future__ import annotations

import hashlib
import inspect
import threading
from typing import Any

from ._once import installer

#: Numba's ``compute_live_map`` by its digest -> which blocks its fixed points visit: every
#: block (0.59-0.66), or the blocks the entry reaches, in topological order (0.68)
_LIVE_MAP_NODES = {"bab161d1e0743ec5": "all", "c3ebc82fe4f20a98": "reached"}
#: the digests (sha1 of the source, first 16 hex digits) of the Numba functions whose answers
#: these replace or whose handlers' behaviour :func:`_run_block_rewrite` relies on, as
#: ``{qualified name: digests known}``
_KNOWN = {
    "analysis.compute_live_map": set(_LIVE_MAP_NODES),
    "ssa._run_ssa": {"ced14dd329beb8c8", "22102bcc7ff17cf0"},  # (0.59-0.60, 0.61-0.68)
    "ssa._run_block_rewrite": {"e6885daa20445c93"},
    "ssa._run_ssa_block_pass": {"2018fc188def9df0"},
    "ssa._FreshVarHandler": {"9375fbb5a5d452a1"},
    "ssa._FixSSAVars": {"7cd257acded87c74"},
}

#: per thread: label -> the names of the variables each block of the function whose SSA form
#: is being reconstructed names (None outside :func:`_run_ssa`)
_STATE = threading.local()


def _digest(obj: Any) -> str:
    return hashlib.sha1(inspect.getsource(obj).encode()).hexdigest()[:16]


def compute_live_map(cfg, blocks, var_use_map, var_def_map, *, visits="reached"):
    """The variables live at the entry of each block: the answer of
    ``numba.core.analysis.compute_live_map`` (the same sets, keyed in the order of
    ``blocks``), each fixed point iterated on integers whose bits are the variables.

    Parameters
    ----------
    cfg : numba.core.controlflow.CFGraph
        The blocks' control-flow graph.
    blocks : dict
        label -> ``ir.Block``.
    var_use_map, var_def_map : dict
        label -> the names the block uses before defining them, and defines.
    visits : {"reached", "all"}
        The blocks the fixed points visit, as the installed Numba's do (:data:`_LIVE_MAP_NODES`):
        those the entry reaches, in topological order, or every block. A block not visited
        adds nothing to the blocks after it.
    """
    index: dict[str, int] = {}
    names: list[str] = []

    def bits(group) -> int:
        out = 0
        for name in group:
            i = index.get(name)
            if i is None:
                i = index[name] = len(names)
                names.append(name)
            out |= 1 << i
        return out

    topo = list(cfg.topo_order()) if visits == "reached" else list(blocks)
    use = {label: bits(var_use_map[label]) for label in blocks}
    defs = {label: bits(var_def_map[label]) for label in var_def_map}
    # the names used or defined in any block from which a block is reached (itself included):
    # Numba's def_reach (a block not visited reaches nothing)
    reach = dict.fromkeys(blocks, 0)
    succs = {label: [s for s, _ in cfg.successors(label)] for label in topo}
    changed = True
    while changed:
        changed = False
        for label in topo:
            r = reach[label] | defs[label] | use[label]
            if r != reach[label]:
                reach[label] = r
                changed = True
            for s in succs[label]:
                if reach[s] | r != reach[s]:
                    reach[s] |= r
                    changed = True
    # the names live at each entry: a use, or live at a successor's entry, reached here and
    # not defined here (Numba's liveness, pushed backwards)
    live = dict(use)
    preds = {label: [p for p, _ in cfg.predecessors(label)] for label in topo}
    changed = True
    while changed:
        changed = False
        for label in reversed(topo):
            here = live[label]
            for p in preds[label]:
                new = live[p] | (here & reach.get(p, 0) & ~defs[p])
                if new != live[p]:
                    live[p] = new
                    changed = True
    out = {}
    for label, x in live.items():
        found = set()
        s = bin(x)[:1:-1]  # bit i is character i
        i = s.find("1")
        while i >= 0:
            found.add(names[i])
            i = s.find("1", i + 1)
        out[label] = found
    return out


def _wrap_run_ssa(run_ssa):
    def run_ssa_naming(blocks):
        saved = getattr(_STATE, "names", None)
        _STATE.names = {
            label: {v.name for stmt in block.body for v in stmt.list_vars()}
            for label, block in blocks.items()
        }
        try:
            return run_ssa(blocks)
        finally:
            _STATE.names = saved

    run_ssa_naming.__wrapped__ = run_ssa
    return run_ssa_naming


def _wrap_block_rewrite(block_rewrite, ir):
    def _run_block_rewrite(blocks, states, handler):
        """Numba's block rewrite of SSA reconstruction, handing the blocks that do not name
        ``states["varname"]`` to its result as they are (a new block with the same
        statements, as the handler would give them)."""
        named = getattr(_STATE, "names", None)
        varname = states.get("varname")
        if named is None or varname is None:
            return block_rewrite(blocks, states, handler)
        newblocks = {}
        for label, blk in blocks.items():
            if varname in named.get(label, (varname,)):
                newblocks.update(block_rewrite({label: blk}, states, handler))
            else:
                newblk = ir.Block(scope=blk.scope, loc=blk.loc)
                newblk.body = list(blk.body)
                newblocks[label] = newblk
        return newblocks

    _run_block_rewrite.__wrapped__ = block_rewrite
    return _run_block_rewrite


def _install() -> bool:
    try:
        from numba.core import analysis, ir, ir_utils, ssa

        found = {
            "analysis.compute_live_map": _digest(analysis.compute_live_map),
            "ssa._run_ssa": _digest(ssa._run_ssa),
            "ssa._run_block_rewrite": _digest(ssa._run_block_rewrite),
            "ssa._run_ssa_block_pass": _digest(ssa._run_ssa_block_pass),
            "ssa._FreshVarHandler": _digest(ssa._FreshVarHandler),
            "ssa._FixSSAVars": _digest(ssa._FixSSAVars),
        }
    except (ImportError, AttributeError, OSError, TypeError):
        return False
    if any(found[k] not in _KNOWN[k] for k in _KNOWN):
        return False
    live_map = analysis.compute_live_map
    visits = _LIVE_MAP_NODES[found["analysis.compute_live_map"]]

    def live_map_bits(cfg, blocks, var_use_map, var_def_map):
        return compute_live_map(cfg, blocks, var_use_map, var_def_map, visits=visits)

    live_map_bits.__wrapped__ = live_map  # type: ignore[attr-defined]
    analysis.compute_live_map = live_map_bits
    if ir_utils.compute_live_map is live_map:
        ir_utils.compute_live_map = live_map_bits
    ssa._run_ssa = _wrap_run_ssa(ssa._run_ssa)
    ssa._run_block_rewrite = _wrap_block_rewrite(ssa._run_block_rewrite, ir)
    return True


#: Put the two analyses in place in Numba (once per process); True if they are.
#: ``ADAPTARM_IR_ANALYSES=0``: never.
install = installer("ADAPTARM_IR_ANALYSES", _install)
