"""
The paper's Fig. 3: opening of closed-list nodes against exploration step.

matplotlib is imported inside the function (Agg backend, no screen needed),
so importing the core never pays for it.
"""

from __future__ import annotations

from pathlib import Path

from ..core.planner import CagingResult


def plot_closed_list(result: CagingResult, path, title: str = '') -> Path:
    """
    Write Fig. 3 for ``result`` as a PNG at ``path`` and return the path.

    Immobilizing grasps (local minima) are marked with triangles, puncture
    grasps with circles, the escape with a cross; the caging-set bounds are
    drawn as dashed horizontal lines.
    """
    import matplotlib
    matplotlib.use('Agg', force=False)
    import matplotlib.pyplot as plt

    d = result.closed_list_openings
    steps = range(len(d))
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    ax.plot(steps, d, '-', color='0.55', lw=1, label='closed list')
    ax.plot(steps, d, '.', color='0.3', ms=3)
    if result.minima_steps:
        ax.plot(result.minima_steps, d[result.minima_steps], 'v', color='tab:green',
                ms=8, label='immobilizing grasp')
    if result.puncture_steps:
        ax.plot(result.puncture_steps, d[result.puncture_steps], 'o', color='tab:red',
                ms=7, mfc='none', mew=2, label='puncture grasp')
    if result.escape is not None and len(d) > 1:
        ax.plot([len(d) - 1], [d[-1]], 'x', color='k', ms=9, mew=2, label='escape')
    sets = [s for s in [result.initial, *result.intermediate, result.maximal] if s is not None]
    for caging_set in {id(s): s for s in sets}.values():
        ax.axhline(caging_set.sigma, ls='--', lw=0.8, color='tab:red', alpha=0.6)
    ax.set_xlabel('exploration step')
    ax.set_ylabel('interfinger distance d')
    ax.set_title(title or 'Closed list of the caging-graph search')
    ax.legend(loc='best', fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
