"""
The node process against faults, from a client process (short run of bench/node_faults.py).

A real ``cage_planner_node`` process (launch-free, loopback discovery, this
run's ROS_DOMAIN_ID): bad requests of every field, 8 concurrent clients
checked against the in-process core, a worker killed while two requests
run, a deadline (met by killing the worker, or by the worker's own clock:
whichever comes first), a burst of 2,000 objects; the node stays alive,
its memory bounded, and answers at the end.
"""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load_bench():
    path = ROOT / 'bench' / 'node_faults.py'
    spec = importlib.util.spec_from_file_location('node_faults', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_node_process_survives_every_fault():
    lines = []
    figures = _load_bench().run(rounds=1, burst=2000, slack=0.2, log=lines.append)
    assert set(figures['outcomes']) == {'bad requests', 'concurrent', 'killed worker',
                                        'deadline', 'burst', 'final request'}, lines
    assert figures['deadline_s'] < 0.7
    # bounded: the burst's 2,000 objects leave at most cache_size (16) small meshes
    assert figures['rss_mb']['after'] - figures['rss_mb']['before'] < 50.0, figures
    assert figures['node_exit'] == 0
