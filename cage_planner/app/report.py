"""
A caging result as text, from its JSON form.

One formatter for every front end: ``cage-planner solve`` formats
``CagingResult.to_dict()`` (README, "Output format"), the ROS demo the same
dict rebuilt once from the response message
(:func:`cage_planner.ros.conversions.result_msg_to_dict`), so both print the
same lines. The text is for people, not a parsing contract (``--json`` is).

A grasp prints as ``edge 12 - edge 40, opening 0.022, fingers at X1 Y1 Z1
X2 Y2 Z2``: the coordinates with repr digits and in the order of ``solve
--grasp``, so the six numbers can be pasted back and name the same points.
"""

from __future__ import annotations


def caging_sets(data: dict) -> list[tuple[str, dict]]:
    """
    Return the distinct caging sets of a result dict, smallest first, with their kinds.

    With a single puncture ``initial`` and ``maximal`` hold the same set: it
    is returned once, as the initial one. Empty when not caged.
    """
    if not data['caged']:
        return []
    sets = [('initial', data['initial'])]
    sets += [('intermediate', s) for s in data['intermediate']]
    if data['maximal'] != data['initial']:
        sets.append(('maximal', data['maximal']))
    return sets


def format_point(p) -> str:
    """Format a point as ``X Y Z`` with repr digits (it reads back exactly)."""
    return ' '.join(repr(float(v)) for v in p)


def format_grasp(grasp: dict) -> str:
    """Format a grasp dict (``Grasp.to_dict()``): features, opening, finger points."""
    return (f"{grasp['features'][0]} - {grasp['features'][1]}, opening "
            f"{grasp['distance']:.6g}, fingers at {format_point(grasp['p1'])}  "
            f"{format_point(grasp['p2'])}")


def format_result(data: dict, title: str | None = None) -> str:
    """
    Format a caging result in its JSON form as lines of text.

    Parameters
    ----------
    data : dict
        ``CagingResult.to_dict()``, or the same from a message.
    title : str, optional
        A first line (e.g. the object and its size).

    """
    requested = data['requested']
    lines = [] if title is None else [title]
    lines.append(f"requested grasp: opening {requested['distance']:.6g}, fingers at "
                 f"{format_point(requested['p1'])}  {format_point(requested['p2'])}")
    if not data['caged']:
        lines.append('squeezing from this grasp lets the object slip out: the fingers '
                     'reach each other (no immobilizing grasp, no caging set)')
    else:
        lines.append('immobilizing grasp reached by squeezing: '
                     + format_grasp(data['immobilizing']))
        sets = caging_sets(data)
        for kind, caging_set in sets:
            lines.append(f"{kind} caging set: openings [{caging_set['sigma_0']:.6g}, "
                         f"{caging_set['sigma']:.6g})  {len(caging_set['immobilizing'])} "
                         f"immobilizing grasp(s); puncture {format_grasp(caging_set['puncture'])}")
        if len(sets) == 1:
            lines.append('maximal caging set: the initial set (one puncture leads to escape)')
        lines.append(_request_line(data, sets))
        lines.append(_depth_line(data))
    if data['escape'] is not None:
        lines.append(f"escape at {format_grasp(data['escape'])}")
    for tunnel in data['tunnels']:
        end = ('the fingers meet' if tunnel['fingers_meet'] else
               f"it hits the object at {format_point(tunnel['hit'])}")
        lines.append(f"tunnel from the false immobilizing grasp {format_grasp(tunnel['start'])}: "
                     f"finger {tunnel['moved_finger']} retracts, {end}; ends at "
                     f"{format_grasp(tunnel['end'])}")
    total = data['nodes_total']
    share = f" of {total} ({100.0 * data['nodes_evaluated'] / total:.2f}%)" if total else ''
    lines.append(f"search: {data['steps']} steps, {data['nodes_evaluated']} nodes evaluated"
                 f"{share}, {data['seconds']:.3f} s")
    return '\n'.join(lines)


def _depth_line(data):
    """
    Give the cage's depth sigma_max - sigma_0, flagged when ``data`` says it is shallow.

    ``data['shallow']`` and ``data['min_depth']`` are the CLI's (``solve``
    judges the depth against ``--min-depth``); without them only the depth
    is printed.
    """
    depth = data['maximal']['sigma'] - data['immobilizing']['distance']
    line = f'cage depth (sigma_max - sigma_0): {depth:.6g}'
    if data.get('shallow'):
        line += (f" < minimum {data['min_depth']:.3g}: SHALLOW, not a usable cage (float or "
                 'tessellation noise; --min-depth sets the minimum)')
    return line


def _request_line(data, sets):
    """Say which caging set holds the requested opening (the core's ``request_in``)."""
    opening = data['requested']['distance']
    kind = data['request_in']
    if kind is None:
        return (f'your grasp at opening {opening:.6g} is at or above sigma_max = '
                f"{data['maximal']['sigma']:.6g}: not caged at this opening (the object can "
                'escape before the fingers close)')
    holding = next((s for k, s in sets if k == kind and opening < s['sigma']), None)
    bound = '' if holding is None else f" (sigma = {holding['sigma']:.6g})"
    return f'your grasp at opening {opening:.6g} is inside the {kind} caging set{bound}'
