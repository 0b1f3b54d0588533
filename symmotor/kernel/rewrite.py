"""Rewrites of a step's expression graph for the in-place kernel: rank-one updates found,
the step cut around them, activations passed as Kronecker factors, batched ``exp``.

:func:`cut_step` takes a step Function ``(state..., t, consts...) -> (state'...,
records...)``, inlines it, recognises every state output of the form ``W + rate * (c
g^T)`` (what :func:`symmotor.networks.rbf.online_update` builds) and cuts the graph in two
CasADi Functions: ``pre`` (everything computed from the old state, including the factors
``rate, c, g``) and ``post`` (outputs that read the updated weights, such as the RK4 arm
step), the updated weights substituted by symbols (``casadi.graph_substitute``). No
equation is rewritten: ``pre`` and ``post`` are subgraphs of the step.

Guarantees
----------
- Reference mode: ``pre`` and ``post`` hold the step's own operations, in its order; with
  the rank-one update ``W += rate * (c g^T)`` done as the step does it elementwise, the
  kernel's results are bit-identical to the interpreted step.
- Fast mode may in addition (all exact rewrites of the graph, different rounding only
  where sums are reordered):

  - defer the update of a 2-row weight that ``post`` does not read and ``pre`` reads
    only through one product ``W g`` with its own update's activation (the forward nets):
    step k's update is applied in the pass over ``W`` that forms step k+1's product
    (:func:`_deferrable`). ``pre`` is then cut at those products: ``pre_a`` computes the
    activations, the driver the products, ``pre`` the rest, taking what ``pre_a``
    computed on the way instead of computing it again;
  - pass such an activation ``kron(a, b)`` that nothing else reads as its two factors;
  - keep one copy of an activation vector shared by several weight updates;
  - evaluate the ``exp`` of the factors of each Kronecker product as one vector ``exp``
    (:func:`batched_exp`; the same values, each ``exp`` of one number).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["StepCut", "cut_step", "batched_exp"]


@dataclass(frozen=True)
class StepCut:
    """A step Function cut around its in-place weight updates (:func:`cut_step`).

    Output indices ``k`` are the step's; ``weights`` are the in-place weights as
    ``(input index, output index)`` pairs, in the order of the driver's counters.

    Parameters
    ----------
    pre : casadi.Function
        Everything computed from the old state: first, for each weight, its factors
        (``pre_parts``), then the small state outputs (``small``), then the records it
        computes (``pre_rec``). In fast mode with deferred updates it also takes the
        deferred products, the activations it reads and ``pre_a``'s shared nodes.
    post : casadi.Function
        Outputs that read the updated weights (``post_out``), from the step's inputs and
        the new values of ``cut_keys``.
    pre_a : casadi.Function or None
        The activations of the deferred updates (``act_parts``) and the nodes ``pre``
        takes from it (sizes ``n_shared``); ``None`` without deferred updates.
    weights : list of tuple
        ``(input index, output index)`` of every weight updated in place.
    small : list of int
        State outputs computed by ``pre`` (committed after ``post``).
    post_out : list of int
        Outputs of ``post``.
    cut_keys : list of int
        State outputs whose new values ``post`` reads: the weights, then ``small``.
    pre_parts : list of tuple
        ``(part, output index)`` of ``pre``'s first outputs, part ``"rate"``, ``"c"`` or
        ``"g"``.
    pre_rec : list of int
        Records computed by ``pre``.
    g_alias : dict
        Weight output -> the weight output whose activation copy it reads (fast mode).
    deferred : dict
        Weight output -> ``(product W g, activation g)`` of the deferred updates.
    act_parts : list of list
        Per activation of the deferred updates, its factors (two for a Kronecker product
        nothing else reads, else the activation itself).
    act_needed : list of bool
        Per activation, whether ``pre`` reads it.
    act_of : dict
        Deferred weight output -> index of its activation.
    n_shared : list of int
        Sizes of the nodes ``pre_a`` passes to ``pre``.
    """

    pre: ca.Function
    post: ca.Function
    pre_a: object
    weights: list
    small: list
    post_out: list
    cut_keys: list
    pre_parts: list
    pre_rec: list
    g_alias: dict
    deferred: dict
    act_parts: list
    act_needed: list
    act_of: dict
    n_shared: list


def cut_step(step, state, records, mode):
    """The :class:`StepCut` of ``step`` in kernel ``mode``.

    Parameters
    ----------
    step : casadi.Function
        The step (dense inputs and outputs).
    state : list of tuple
        ``(input index, output index)`` of each state variable.
    records : list of int
        Outputs that are per-step records.
    mode : {"reference", "fast"}
        Kernel mode: ``"fast"`` adds the rewrites listed in this module's docstring.

    Raises
    ------
    ValueError
        If an output that reads an updated weight also reads its old value (naming both).
    """
    names_in, names_out = step.name_in(), step.name_out()
    ins = step.mx_in()
    outs = step.call(ins, True, False)
    rank1 = {}
    for i, k in state:
        r = _rank_one(outs[k], ins[i])
        if r is not None:
            rank1[k] = (i, r)
    news = {k: ca.MX.sym(names_out[k], outs[k].sparsity()) for _, k in state}
    r_keys = list(rank1)


    def cut(expr, keys):
        return ca.graph_substitute(expr, [outs[j] for j in keys], [news[j] for j in keys])

    post = [k for k in range(step.n_out()) if k not in rank1
            and any(ca.depends_on(cut(outs[k], r_keys), news[j]) for j in r_keys)]
    small = [k for _, k in state if k not in rank1 and k not in post]
    cut_keys = r_keys + small
    post_exprs = [cut(outs[k], cut_keys) for k in post]
    for k, e in zip(post, post_exprs):
        for j in r_keys:
            if ca.depends_on(e, ins[rank1[j][0]]):
                raise ValueError(
                    f"{step.name()}: output {names_out[k]} reads the old value of "
                    f"{names_in[rank1[j][0]]}, which the kernel updates in place")
    weights = [(rank1[k][0], k) for k in r_keys]   # (input index, output index)
    pre_rec = [k for k in records if k not in post]
    others = [outs[k] for k in small + pre_rec]
    deferred = _deferrable(ins, news, rank1, post_exprs, others) if mode == "fast" else {}
    pre_outs, pre_names = [], []
    pre_parts, g_alias = [], {}  # (part, output index) of pre's first outputs
    for k in r_keys:
        rate, c, gT = rank1[k][1]
        parts = [("rate", rate), ("c", c), ("g", gT)]
        if k in deferred:  # its activation comes from pre_a
            parts = parts[:2]
        elif mode == "fast":  # one copy of an activation vector shared by weights
            same = [j for j in pre_parts if j[0] == "g"
                    and ca.is_equal(rank1[j[1]][1][2], gT, 1)]
            if same:
                g_alias[k] = same[0][1]
                parts = parts[:2]
        for part, e in parts:
            pre_outs.append(e)
            pre_names.append(f"{names_out[k]}_{part}")
            pre_parts.append((part, k))
    pre_outs += others
    pre_names += [names_out[k] for k in small + pre_rec]
    base = step.name()
    pre_a, act_parts, act_needed, act_of = None, [], [], {}
    n_shared = []
    if deferred:  # pre cut at the deferred products: pre_a -> products -> pre
        acts = []  # (activation, symbol)
        y_syms = {}
        for k, (prod, rhs) in deferred.items():
            if not any(ca.is_equal(rhs, e, 0) for e, _ in acts):
                acts.append((rhs, ca.MX.sym(f"g{len(acts)}", rhs.sparsity())))
            y_syms[k] = ca.MX.sym(f"{names_out[k]}_Wg", prod.sparsity())
        pre_outs = ca.graph_substitute(
            pre_outs, [deferred[k][0] for k in y_syms] + [e for e, _ in acts],
            list(y_syms.values()) + [v for _, v in acts])
        act_of = {k: next(q for q, (e, _) in enumerate(acts) if ca.is_equal(rhs, e, 0))
                  for k, (_, rhs) in deferred.items()}
        # an activation kron(a, b) that pre does not read itself is passed as its two
        # factors: the driver's pass forms each g_j = a_p b_r where it needs it
        act_needed = [any(ca.depends_on(e, v) for e in pre_outs) for _, v in acts]
        act_parts = [[e.dep(0), e.dep(1)] if _kron_factors(e) and not needed
                     else [e] for (e, _), needed in zip(acts, act_needed)]
        a_outs = [e for parts in act_parts for e in parts]
        a_names = [f"g{q}_{j}" for q, parts in enumerate(act_parts)
                   for j in range(len(parts))]
        g_in = [(q, v) for q, (_, v) in enumerate(acts) if act_needed[q]]
        extra = list(y_syms.values()) + [v for _, v in g_in]
        # what pre_a computes on the way to the activations is passed on, not redone
        shared = _shared_nodes(ins, a_outs, ins + extra, pre_outs)
        n_shared = [e.nnz() for e in shared]
        shared_syms = [ca.MX.sym(f"h{j}", e.sparsity()) for j, e in enumerate(shared)]
        pre_outs = ca.graph_substitute(pre_outs, shared, shared_syms)
        pre_a = ca.Function(f"{base}_pre_a", ins, a_outs + shared, names_in,
                            a_names + [f"h{j}" for j in range(len(shared))])
        pre = ca.Function(
            f"{base}_pre", ins + extra + shared_syms, pre_outs,
            names_in + [f"{names_out[k]}_Wg" for k in y_syms]
            + [f"g{q}" for q, _ in g_in] + [f"h{j}" for j in range(len(shared))],
            pre_names)
    else:
        pre = ca.Function(f"{base}_pre", ins, pre_outs, names_in, pre_names)
    post_fn = ca.Function(f"{base}_post", ins + [news[k] for k in cut_keys], post_exprs,
                          names_in + [names_out[k] + "_new" for k in cut_keys],
                          [names_out[k] for k in post])
    if mode == "fast":  # one vector exp per activation
        pre, post_fn = batched_exp(pre), batched_exp(post_fn)
        if pre_a is not None:
            pre_a = batched_exp(pre_a)
    return StepCut(pre=pre, post=post_fn, pre_a=pre_a, weights=weights, small=small,
                   post_out=post, cut_keys=cut_keys, pre_parts=pre_parts,
                   pre_rec=pre_rec, g_alias=g_alias, deferred=deferred,
                   act_parts=act_parts, act_needed=act_needed, act_of=act_of,
                   n_shared=n_shared)


def _deferrable(ins, news, rank1, post_exprs, others):
    """The rank-one updates of the fast mode that can wait for the next step's product:
    ``{output index: (product W g, activation g)}``.

    A 2-row weight ``W`` qualifies when ``post`` does not read its new value and its only
    use in ``pre`` is one product ``W g`` with the activation of its own update
    (``W + rate c g^T``), an activation that reads no deferred weight. The driver then
    applies step k's update in the pass over ``W`` that forms step k+1's product (and
    once more after the last step): ``W`` is read and written once per step instead of
    being read for the product and again for the update. The updates and the product
    are the same up to rounding (another order of sums and products).
    """
    cands = {k for k, (i, _) in rank1.items() if ins[i].size1() == 2
             and not any(ca.depends_on(e, news[k]) for e in post_exprs)}
    while cands:
        exprs = [e for k, (_, parts) in rank1.items()
                 for e in (parts[:2] if k in cands else parts)] + others
        probe = ca.Function("probe", ins, exprs)
        found, seen = {}, {}
        for q in range(probe.n_instructions()):
            if probe.instruction_id(q) != ca.OP_MTIMES:
                continue
            e = probe.instruction_MX(q)
            for k in cands:
                if ca.is_equal(e.dep(1), ins[rank1[k][0]], 0):
                    seen[k] = seen.get(k, 0) + 1
                    found[k] = (e, e.dep(2))
        ok = {k for k in cands if seen.get(k) == 1 and found[k][0].dep(0).is_zero()
              and ca.is_equal(rank1[k][1][2], found[k][1].T, 2)
              and not any(ca.depends_on(found[k][1], ins[rank1[j][0]]) for j in cands)}
        if ok:
            nodes = [found[k][0] for k in ok]
            syms = [ca.MX.sym("y", e.sparsity()) for e in nodes]
            sub = ca.graph_substitute(exprs, nodes, syms)
            ok = {k for k in ok
                  if not any(ca.depends_on(e, ins[rank1[k][0]]) for e in sub)}
        if ok == cands:
            return {k: found[k] for k in sorted(cands)}
        cands = ok
    return {}



def _rank_one(expr, W):
    """``(rate, c, gT)`` when ``expr`` is ``W + rate * mac(0, c, gT)`` (the graph of
    :func:`symmotor.networks.rbf.online_update`, ``W + rate * (c g^T)``), else ``None``."""
    if not expr.is_op(ca.OP_ADD):
        return None
    a, b = expr.dep(0), expr.dep(1)
    if ca.is_equal(b, W, 0):
        a, b = b, a
    if not ca.is_equal(a, W, 0):
        return None
    rate, m = ca.MX(1.0), b
    if b.is_op(ca.OP_MUL):
        p, q = b.dep(0), b.dep(1)
        if p.numel() == 1 and q.is_op(ca.OP_MTIMES):
            rate, m = p, q
        elif q.numel() == 1 and p.is_op(ca.OP_MTIMES):
            rate, m = q, p
        else:
            return None
    if not m.is_op(ca.OP_MTIMES) or not m.dep(0).is_zero():
        return None
    c, gT = m.dep(1), m.dep(2)
    if (c.shape != (W.size1(), 1) or gT.shape != (1, W.size2()) or not c.is_dense()
            or not gT.is_dense() or not W.is_dense() or not rate.is_dense()):
        return None
    return rate, c, gT


_LEAF_OPS = (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER)


def _shared_nodes(a_in, a_out, b_in, b_out):
    """The nodes of ``Function(a_in, a_out)`` that ``Function(b_in, b_out)`` reads: those
    used by one of its own operations or returned by it (constants and multi-output calls
    aside). Passed from the first Function to the second, they are computed once."""
    fa = ca.Function("a", a_in, a_out)
    mine = {}
    for q in range(fa.n_instructions()):
        if fa.instruction_id(q) not in _LEAF_OPS:
            e = fa.instruction_MX(q)
            mine[e.__hash__()] = e
    fb = ca.Function("b", b_in, b_out)
    found = {}
    for q in range(fb.n_instructions()):
        if fb.instruction_id(q) in _LEAF_OPS:
            continue
        e = fb.instruction_MX(q)
        if e.__hash__() in mine:
            continue
        for j in range(e.n_dep()):
            d = e.dep(j)
            if d.__hash__() in mine and d.n_primitives() == 1 and not d.is_constant():
                found[d.__hash__()] = d
    for e in b_out:
        if e.__hash__() in mine:
            found[e.__hash__()] = e
    return list(found.values())


def _kron_factors(e):
    """True when ``e`` is ``kron(a, b)`` of two dense columns with 2 to 8 rows in ``b``
    (the last factor of an RBF net's activation, :meth:`symmotor.networks.rbf.Grid`)."""
    if not e.is_op(ca.OP_KRON):
        return False
    a, b = e.dep(0), e.dep(1)
    return (a.size2() == 1 and b.size2() == 1 and a.is_dense() and b.is_dense()
            and 2 <= b.size1() <= 8)


def _exp_groups(f):
    """The ``exp`` nodes of ``f`` that are factors of one Kronecker product, grouped by
    product (in factor order): the 1-D Gaussians of one RBF activation
    (:meth:`symmotor.networks.rbf.Grid.activations`)."""
    groups = {}  # outermost product so far -> its exp factors
    for q in range(f.n_instructions()):
        if f.instruction_id(q) != ca.OP_KRON:
            continue
        e = f.instruction_MX(q)
        mine = []
        for j in range(2):
            d = e.dep(j)
            if d.is_op(ca.OP_KRON):  # an inner product: its factors become this one's
                mine += groups.pop(d.__hash__(), [])
            elif d.is_op(ca.OP_EXP) and d.size2() == 1:
                mine.append(d)
        groups[e.__hash__()] = mine
    return [g for g in groups.values() if len(g) > 1]


def batched_exp(f):
    """``f`` with the ``exp`` of the factors of each Kronecker product evaluated as one
    vector ``exp`` (one vectorised loop instead of one short loop per factor; the same
    values, each ``exp`` of one number). Products are rewritten one at a time, earliest
    first, so that a later product's factors are read from the rewritten graph."""
    ins = f.mx_in()
    outs = f.call(ins, True, False)
    n_groups = len(_exp_groups(f))
    for _ in range(n_groups):  # each pass rewrites one product; never more passes
        groups = _exp_groups(ca.Function("probe", ins, outs))
        if not groups:
            break
        group = groups[0]
        sizes = np.cumsum([0] + [e.numel() for e in group]).tolist()
        parts = ca.vertsplit(ca.exp(ca.vertcat(*[e.dep(0) for e in group])), sizes)
        outs = ca.graph_substitute(outs, group, parts)
    if not n_groups:
        return f
    return ca.Function(f.name(), ins, outs, f.name_in(), f.name_out())
