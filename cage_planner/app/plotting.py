"""
Plots of a result: the paper's Fig. 3 and a 3D view of the escape.

:func:`plot_closed_list` is Fig. 3 (opening of closed-list nodes against
exploration step); :func:`plot_escape_3d` shows the object, the explored
contacts (Figs. 1-2), the escape path and the grasps in 3D (mplot3d).
matplotlib is imported inside the functions (Agg backend, no screen
needed), so importing the core never pays for it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.planner import CagingResult
from ..core.polyhedron import Polyhedron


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
    ax.set_ylabel('opening (m)')
    ax.set_title(title or 'Closed list of the caging-graph search')
    ax.legend(loc='best', fontsize=8)
    return _save(fig, path)


def plot_escape_3d(result: CagingResult, poly: Polyhedron, path, title: str = '') -> Path:
    """
    Write a 3D view of ``result`` on ``poly`` as a PNG at ``path`` and return the path.

    The object (translucent triangles), the explored contacts (both fingers
    of every closed-list node, the paper's Figs. 1-2, coloured by opening),
    the escape path (``result.escape_path``: one line per finger, from the
    immobilizing grasp over the maximal puncture to the escape), and the
    immobilizing (green), puncture (orange) and escape (magenta) grasps.
    """
    import matplotlib
    matplotlib.use('Agg', force=False)
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(7, 6), dpi=120)
    ax = fig.add_subplot(projection='3d')
    ax.add_collection3d(Poly3DCollection(poly.vertices[poly.faces], facecolor=(0.7, 0.7, 0.75),
                                         edgecolor=(0.5, 0.5, 0.55, 0.3), linewidth=0.2,
                                         alpha=0.25))
    points, openings = result.closed_list_points, result.closed_list_openings
    if len(points):
        both = np.concatenate([points[:, 0], points[:, 1]])
        low = None if result.immobilizing is None else result.immobilizing.distance
        shade = ax.scatter(*both.T, c=np.concatenate([openings, openings]), cmap='viridis',
                           vmin=low, s=4, depthshade=False, label='explored contacts')
        fig.colorbar(shade, ax=ax, shrink=0.6, label='opening d (closed list)')
    if result.escape_path:
        for finger, style in ((0, '-'), (1, '--')):
            line = np.array([g.p2 if finger else g.p1 for g in result.escape_path])
            ax.plot(*line.T, style, color='tab:cyan', lw=2,
                    label=f'escape path, finger {finger + 1}')
    sets = [s for s in [result.initial, *result.intermediate, result.maximal] if s is not None]
    marks = [(result.immobilizing, 'tab:green', 'immobilizing grasp'),
             *[(s.puncture, 'tab:orange', None) for s in {id(s): s for s in sets}.values()],
             (result.escape, 'm', 'escape')]
    labelled = set()
    for grasp, color, label in marks:
        if grasp is None:
            continue
        label = label or 'puncture grasp'
        fingers = np.array([grasp.p1, grasp.p2])
        ax.plot(*fingers.T, 'o-', color=color, ms=6,
                label=None if label in labelled else label)
        labelled.add(label)
    low, high = poly.vertices.min(axis=0), poly.vertices.max(axis=0)
    centre, half = (low + high) / 2, (high - low).max() / 2
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_zlabel('z (m)')
    ax.set_title(title or 'Escape path and explored contacts')
    ax.legend(loc='upper left', fontsize=7)
    return _save(fig, path)


def _save(fig, path) -> Path:
    """Write ``fig`` to ``path`` (folders made as needed), close it, return the path."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
