"""Table 1's numbers: the JSON document, with means and 95% t-intervals over seeds."""
from __future__ import annotations

import math

import numpy as np
from scipy import stats

from .experiment import Cell

#: Table 1 of the paper: (Sum Len(P) m, Sum alpha_d(P), fitness); Dombi on the hospital was not planned.
PAPER: dict[str, dict[str, tuple[float | None, float | None, float]]] = {
    'lab': {'fuzzy_max': (472.0, 4253.0, 0.8223), 'fuzzy_dombi': (523.0, 3954.0, 0.7349),
            'dempster_shafer': (465.0, 4385.0, 0.8529), 'bayes': (458.0, 3591.0, 0.8753)},
    'hospital': {'fuzzy_max': (592.0, 3568.0, 0.7257), 'fuzzy_dombi': (None, None, 0.2374),
                 'dempster_shafer': (552.0, 3492.0, 0.6239), 'bayes': (500.5, 3224.0, 0.8125)},
}
FIELDS = ('fitness', 'fitness_free', 'fitness_perimeter', 'sum_length_m', 'sum_alpha', 'found', 'collisions',
          'unsafe_paths', 'min_clearance_m', 'sum_length_common_m', 'sum_alpha_common', 'common')
COUNTS = ('found', 'collisions', 'unsafe_paths', 'common')



def _interval(values: list[float]) -> tuple[float, list[float]]:
    mean = float(np.mean(values))
    if len(values) < 2:
        return mean, [mean, mean]
    half = float(stats.t.ppf(0.975, len(values) - 1) * np.std(values, ddof=1) / math.sqrt(len(values)))
    return mean, [mean - half, mean + half]


def summarise(results: dict[str, dict[str, list[Cell]]], seeds: list[int]) -> dict:
    """The JSON document: ``{"worlds": {world: {rule: {field: value, ...}}}}``.

    With several seeds each field holds the mean over seeds, ``<field>_ci95`` the 95% t-interval of
    the mean and ``per_seed`` the raw values.
    """
    doc: dict = {'seeds': seeds, 'worlds': {}}
    for world, rules in results.items():
        doc['worlds'][world] = {}
        for rule, cells in rules.items():
            rows = [c.evaluation.as_dict() | {'sum_length_common_m': c.evaluation.sum_length_common_m,
                                               'sum_alpha_common': c.evaluation.sum_alpha_common,
                                               'common': c.evaluation.common} for c in cells]
            entry: dict = {}
            for f in FIELDS:
                if f == 'min_clearance_m':      # the smallest over seeds (None: no path in any seed)
                    found = [r[f] for r in rows if r[f] is not None]
                    entry[f] = min(found) if found else None
                    continue
                values = [float(r[f]) for r in rows]
                if len(seeds) > 1:
                    entry[f], entry[f + '_ci95'] = _interval(values)
                else:
                    entry[f] = values[0] if f not in COUNTS else int(values[0])
            entry['pairs'] = rows[0]['pairs']
            if len(seeds) > 1:
                entry['per_seed'] = {f: [r[f] for r in rows] for f in FIELDS}
            paper = PAPER.get(world, {}).get(rule)
            if paper:
                entry['paper'] = {'sum_length_m': paper[0], 'sum_alpha': paper[1], 'fitness': paper[2]}
            doc['worlds'][world][rule] = entry
    return doc
