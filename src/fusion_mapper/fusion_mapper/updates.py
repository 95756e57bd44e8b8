"""The four rules' updates of listed cells, compiled: one function per rule, each the paper's
equation rearranged into the per-cell reduction its grid keeps (:mod:`.grids` lists the states).

Every update takes the same arguments: the rule's ``state`` (layers of flat cells), ``count``
(flat), the Dombi ``lam`` (only fuzzy_dombi reads it), and the ``n`` listed cells: flat indices
``cell``, evidence ``m_o``, ``m_e``, and scratch ``t``. A cell with any evidence is counted once.
The kernel calls :func:`rule_update` with its rule id as a compile-time constant, which picks one
of them when the kernel compiles, so a grid of one rule compiles that rule alone; EVERY_RULE picks
:func:`every_rule`, which chooses at run time (several rules fused from one listing).
"""
from __future__ import annotations

import math

from numba import njit, types
from numba.core.errors import TypingError
from numba.extending import overload

FUZZY_MAX, FUZZY_DOMBI, BAYES, DEMPSTER_SHAFER = range(4)
EVERY_RULE = -1                 # the rules of the model, each from the same list
_EPS = 2.0 ** -53               # 1 - _EPS is the largest double below 1
_LOGIT_MAX = 36.7368005696771   # logit(1 - 2^-53)
_TINY = 1e-300
_FOLD = 1e-30                   # a pending product below this is folded into its sum of logarithms
_RATIO_MAX = math.exp(_LOGIT_MAX)
_RATIO_MIN = 1.0 / _RATIO_MAX


@njit(cache=True, nogil=True)
def fuzzy_max_update(state, count, lam, n, cell, m_o, m_e, t):
    """Eq. 5 with u = max: E <- max(E, m_E), O <- max(O, m_O) (state[0] E, state[1] O)."""
    for k in range(n):
        i = cell[k]
        state[0, i] = max(state[0, i], m_e[k])
        state[1, i] = max(state[1, i], m_o[k])
        count[i] += 1 if (m_o[k] > 0.0) | (m_e[k] > 0.0) else 0


@njit(cache=True, nogil=True)
def fuzzy_dombi_update(state, count, lam, n, cell, m_o, m_e, t):
    """Eq. 6 iterated: T <- T + (mu / (1 - mu))^lam for E (state[0]) and O (state[1]); the
    membership is T^(1/lam) / (1 + T^(1/lam)). Whole powers for lam = 1, 2, 4."""
    for layer in range(2):
        total = state[layer]
        m = m_e if layer == 0 else m_o
        for k in range(n):
            if m[k] > 0.0:
                ratio = m[k] / (1.0 - m[k]) if m[k] < 1.0 else math.inf
                if lam == 4.0:
                    sq = ratio * ratio
                    total[cell[k]] += sq * sq
                elif lam == 2.0:
                    total[cell[k]] += ratio * ratio
                elif lam == 1.0:
                    total[cell[k]] += ratio
                else:
                    total[cell[k]] += math.pow(ratio, lam)
    for k in range(n):
        count[cell[k]] += 1 if (m_o[k] > 0.0) | (m_e[k] > 0.0) else 0


@njit(cache=True, nogil=True)
def bayes_update(state, count, lam, n, cell, m_o, m_e, t):
    """Eq. 11-12 iterated in log-odds: L <- L + logit(P), P = (1 + m_O - m_E) / 2 (eq. 11).

    state[0]: the log-odds L plus a pending product Q (state[1], 0 for an empty product) of odds
    ratios: L + log Q is the cell's log-odds. Multiplying saves a logarithm per update; Q is
    folded into L before it could overflow."""
    for k in range(n):
        # odds of eq. 11's P = (1 + m_O - m_E)/2: (1 + d)/(1 - d), d = m_O - m_E
        d = m_o[k] - m_e[k]
        t[k] = min(max((1.0 + d) / max(1.0 - d, _TINY), _RATIO_MIN), _RATIO_MAX)
    for k in range(n):
        if m_o[k] == 0.0 and m_e[k] == 0.0:
            continue
        i = cell[k]
        q = state[1, i]
        q = (q if q != 0.0 else 1.0) * t[k]      # a product of none reads 0 (storage starts at 0: .tiles)
        if q > 1e100 or q < 1e-100:
            state[0, i] += math.log(q)
            q = 1.0
        state[1, i] = q
        count[i] += 1 if (m_o[k] > 0.0) | (m_e[k] > 0.0) else 0


@njit(cache=True, inline='always')
def _fold(state, i, layer, factor):
    """Multiply the pending product state[layer + 3, i] by ``factor``, folding it into the sum of
    logarithms state[layer, i] before it could underflow (a zero factor, only m_I' can be one,
    makes the sum -inf)."""
    q = state[layer + 3, i]
    q = (q if q != 0.0 else 1.0) * factor     # a product of none reads 0 (storage starts at 0: .tiles)
    if q < _FOLD:
        state[layer, i] += math.log(q) if q > 0.0 else -math.inf
        q = 1.0
    state[layer + 3, i] = q


@njit(cache=True, nogil=True)
def dempster_shafer_update(state, count, lam, n, cell, m_o, m_e, t):
    """Eq. 16-17 iterated as log commonalities: a <- a + log(1 - m_E'), b <- b + log(1 - m_O'),
    c <- c + log m_I' (state[0:3]), each a sum of logarithms plus a pending product of its factors
    (state[3:6]), as for bayes: one logarithm per ~100 updates instead of a log1p per factor."""
    for k in range(n):
        mo = m_o[k]
        me = m_e[k]
        if mo == 0.0 and me == 0.0:
            continue
        i = cell[k]
        fa = 1.0 - min(me, 1.0 - _EPS)
        if mo > 0.0:
            fb = 1.0 - min(mo, 1.0 - _EPS)
            ign = mo + me
            # m_I' <= min(1 - m_E', 1 - m_O') holds exactly; keep it in floats too
            fc = min(1.0 - ign, fa, fb) if ign < 1.0 else 0.0
            _fold(state, i, 1, fb)
        else:
            fc = fa                # m_I' = 1 - m_E' when m_O' = 0
        _fold(state, i, 0, fa)
        _fold(state, i, 2, fc)
        count[i] += 1 if (mo > 0.0) | (me > 0.0) else 0


@njit(cache=True, nogil=True)
def every_rule(state, offsets, count, scratch, rules, lams, n, cell, m_o, m_e, t):
    """Each rule of ``rules`` (ids, with their ``lams``) updates its layers
    state[offsets[q]:offsets[q + 1]] from the same list; the first counts into ``count``, the
    others into ``scratch`` (they count the same cells)."""
    for q in range(rules.shape[0]):
        layers = state[offsets[q]:offsets[q + 1]]
        cells_count = count if q == 0 else scratch
        rule = rules[q]
        if rule == FUZZY_MAX:
            fuzzy_max_update(layers, cells_count, lams[q], n, cell, m_o, m_e, t)
        elif rule == FUZZY_DOMBI:
            fuzzy_dombi_update(layers, cells_count, lams[q], n, cell, m_o, m_e, t)
        elif rule == BAYES:
            bayes_update(layers, cells_count, lams[q], n, cell, m_o, m_e, t)
        else:
            dempster_shafer_update(layers, cells_count, lams[q], n, cell, m_o, m_e, t)


@njit(cache=True, nogil=True)
def update_by_id(rule, state, count, lam, n, cell, m_o, m_e, t):
    """The update of the rule ``rule`` (an id known only at run time: the laser's ray kernel,
    which serves every rule from one compiled function)."""
    if rule == FUZZY_MAX:
        fuzzy_max_update(state, count, lam, n, cell, m_o, m_e, t)
    elif rule == FUZZY_DOMBI:
        fuzzy_dombi_update(state, count, lam, n, cell, m_o, m_e, t)
    elif rule == BAYES:
        bayes_update(state, count, lam, n, cell, m_o, m_e, t)
    else:
        dempster_shafer_update(state, count, lam, n, cell, m_o, m_e, t)


UPDATES = {FUZZY_MAX: fuzzy_max_update, FUZZY_DOMBI: fuzzy_dombi_update, BAYES: bayes_update,
           DEMPSTER_SHAFER: dempster_shafer_update}


def rule_update(rule, state, offsets, count, scratch, rules, lams, n, cell, m_o, m_e, t):
    """Update ``state`` from the n listed cells with the rule ``rule`` (an id, or EVERY_RULE: each
    of ``rules`` into its layers, :func:`every_rule`); compiled code only, ``rule`` a compile-time
    constant."""
    raise NotImplementedError('rule_update is called from compiled code')


@overload(rule_update, prefer_literal=True, inline='always')
def _rule_update(rule, state, offsets, count, scratch, rules, lams, n, cell, m_o, m_e, t):
    """The update :func:`rule_update` names, chosen when its caller compiles."""
    if not isinstance(rule, types.IntegerLiteral):
        raise TypingError('rule_update needs its rule as a compile-time constant')
    if rule.literal_value == EVERY_RULE:
        def every(rule, state, offsets, count, scratch, rules, lams, n, cell, m_o, m_e, t):
            every_rule(state, offsets, count, scratch, rules, lams, n, cell, m_o, m_e, t)
        return every
    update = UPDATES[rule.literal_value]

    def one(rule, state, offsets, count, scratch, rules, lams, n, cell, m_o, m_e, t):
        update(state, count, lams[0], n, cell, m_o, m_e, t)
    return one
