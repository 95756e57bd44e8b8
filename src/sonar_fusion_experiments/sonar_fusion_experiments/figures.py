"""Paper-style figures of Table 1's maps (matplotlib, no display needed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from sonar_fusion_common.world import World

from .experiment import Cell


def figures(out: Path, world: World, cells: dict[str, Cell]) -> list[Path]:
    """Paper-style figures: the true map and each rule's map with the 30 paths drawn on it."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    g = world.geometry
    extent = (g.origin_x, g.origin_x + g.size_m[0], g.origin_y, g.origin_y + g.size_m[1])
    panels = [('true map', world.true_map(), None)] + [(r, c.map, c.evaluation) for r, c in cells.items()]
    written = []
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6))
    for ax, (title, prob, ev) in zip(np.atleast_1d(axes), panels, strict=True):
        ax.imshow(prob, cmap='gray_r', vmin=0, vmax=1, origin='lower', extent=extent, interpolation='nearest')
        if ev is not None:
            for plan, m in zip(ev.plans, ev.path_metrics, strict=True):
                if plan is not None:      # safe paths blue, unsafe ones (too close to a true obstacle) red
                    assert m is not None      # a found path has its metrics
                    ax.plot(plan.points[:, 0], plan.points[:, 1], lw=1.2 if m.unsafe else 0.8,
                            color='tab:red' if m.unsafe else 'tab:blue')
            title = f'{title}: f={ev.fitness.total:.3f}, {ev.found}/{ev.pairs} paths, {ev.unsafe_paths} unsafe'
        else:
            for (sx, sy), (gx, gy) in world.pairs:
                ax.plot([sx, gx], [sy, gy], 'o', ms=2, color='tab:blue')
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f'{world.name}: true map and fused maps with the A* paths', fontsize=10)
    fig.tight_layout()
    path = out / f'fig_{world.name}.png'
    fig.savefig(path, dpi=110)
    # and one file per panel, as the paper's figures 1-10: <world>_true.png, <world>_<rule>.png
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)  # matplotlib.use('Agg') above
    renderer = canvas.get_renderer()
    for ax, (title, _, ev) in zip(np.atleast_1d(axes), panels, strict=True):
        name = 'true' if ev is None else title
        bbox = ax.get_tightbbox(renderer).transformed(fig.dpi_scale_trans.inverted())
        panel = out / f'{world.name}_{name}.png'
        fig.savefig(panel, dpi=110, bbox_inches=bbox)
        written.append(panel)
    plt.close(fig)
    written.append(path)
    return written
