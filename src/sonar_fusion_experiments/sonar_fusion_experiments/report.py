"""Table 1 as Markdown, ours beside the paper's."""
from __future__ import annotations


def _fmt(entry: dict, field: str, digits: int) -> str:
    value = entry[field]
    text = f'{value:.{digits}f}'
    if field + '_ci95' in entry:
        lo, hi = entry[field + '_ci95']
        text += f' [{lo:.{digits}f}, {hi:.{digits}f}]'
    return text


def _clearance(entry: dict) -> str:
    value = entry.get('min_clearance_m')
    return '-' if value is None else f'{value:.2f}'


def markdown(doc: dict) -> str:
    """Table 1 as Markdown, ours beside the paper's."""
    n = len(doc['seeds'])
    head = (f'Seeds: {", ".join(map(str, doc["seeds"]))}' + (' (mean [95% interval])' if n > 1 else '') + '\n\n'
            '| world | rule | Sum Len(P) m | paper | Sum alpha_d(P) | paper | fitness (eq. 19) | paper | f_B | f_P '
            '| found | collisions | unsafe paths | min clearance m | common pairs: Sum Len / Sum alpha |\n'
            '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n')
    lines = []
    for world, rules in doc['worlds'].items():
        for rule, e in rules.items():
            paper = e.get('paper', {})

            def pv(key: str, digits: int, paper=paper) -> str:
                return '-' if paper.get(key) is None else f'{paper[key]:.{digits}f}'
            found = _fmt(e, 'found', 1) if n > 1 else str(e['found'])
            lines.append(f'| {world} | {rule} | {_fmt(e, "sum_length_m", 1)} | {pv("sum_length_m", 1)} | '
                         f'{_fmt(e, "sum_alpha", 0)} | {pv("sum_alpha", 0)} | {_fmt(e, "fitness", 4)} | '
                         f'{pv("fitness", 4)} | {_fmt(e, "fitness_free", 3)} | {_fmt(e, "fitness_perimeter", 3)} | '
                         f'{found}/{e["pairs"]} | {_fmt(e, "collisions", 1 if n > 1 else 0)} | '
                         f'{_fmt(e, "unsafe_paths", 1 if n > 1 else 0)} | {_clearance(e)} | '
                         f'{_fmt(e, "sum_length_common_m", 1)} / {_fmt(e, "sum_alpha_common", 0)} '
                         f'({_fmt(e, "common", 1 if n > 1 else 0)}) |')
    return head + '\n'.join(lines) + '\n'
