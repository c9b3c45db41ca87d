"""The command line on real-style objects: pieces, separate bodies, units, URDF, prepare.

Every command takes its MESH through the object pipeline
(``cage_planner.app.loading``). The object here is the crossed-grooves
block, whose cage is derived by hand in its notes
(``cage_planner.objects.bundled.CROSSED_GROOVES``): sigma_0 = 2c - h1 - h2 =
0.022 m, sigma_max = sigma_0 + min(h1, h2) = 0.030 m.
"""

import json

from cage_planner.app import cli
from cage_planner.objects import bundled
from cage_planner.objects.test_solids import ragged_cup
import numpy as np
import pytest
import trimesh

SHAPE = bundled.CROSSED_GROOVES
SIGMA_0, SIGMA_MAX = SHAPE.sigma_0, SHAPE.sigma_max  # hand derivation (module docstring)
GRASP = [v for p in SHAPE.demo_grasp() for v in p]     # on the two valley edges, metres


def run(capsys, *argv):
    """Run the CLI, return (exit status, stdout, stderr)."""
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_multi_piece_object_is_unioned_and_cages_like_the_block(capsys):
    code, out, err = run(capsys, 'solve', 'grooved_pieces', '--json')
    assert code == 0, err
    data = json.loads(out)
    assert data['caged'] and data['body'] == 0
    assert data['immobilizing']['distance'] == pytest.approx(SIGMA_0, abs=1e-12)
    assert data['maximal']['sigma'] == pytest.approx(SIGMA_MAX, abs=1e-12)
    steps = {step['name']: step['counts'] for step in data['object']['pipeline']['steps']}
    assert steps['union']['unioned_shells'] == 2      # the top pair and the bottom pair
    assert data['object']['unit'] == 'm' and len(data['object']['bodies']) == 1
    code, text, _ = run(capsys, 'solve', 'grooved_pieces')
    assert 'pipeline: union: unioned 2' in text and 'lengths in m' in text.splitlines()[0]


def _two_blocks(tmp_path, shift):
    """Write two crossed-grooves blocks ``shift`` (m) apart along x into one PLY file."""
    block = bundled.load('crossed_grooves')
    other = block.copy()
    other.apply_translation([shift, 0.0, 0.0])
    path = tmp_path / 'two_blocks.obj'
    trimesh.util.concatenate([block, other]).export(path, digits=17)  # float64 exact
    return path


def test_separate_bodies_are_each_planned_and_named(tmp_path, capsys):
    path = _two_blocks(tmp_path, 0.2)  # 0.14 m gap: far beyond the weld tolerance
    code, out, err = run(capsys, 'grasps', path, '--json')
    assert code == 0, err
    data = json.loads(out)
    assert len(data['object']['bodies']) == 2
    # each block has the one cage of its hand derivation
    assert sorted(g['body'] for g in data['grasps']) == [0, 1]
    for grasp in data['grasps']:
        assert grasp['sigma_0'] == pytest.approx(SIGMA_0, abs=1e-12)
        assert grasp['sigma_max'] == pytest.approx(SIGMA_MAX, abs=1e-12)
    shifted = [GRASP[0] + 0.2, *GRASP[1:3], GRASP[3] + 0.2, *GRASP[4:]]
    code, out, err = run(capsys, 'solve', path, '--grasp', *shifted, '--json')
    assert code == 0, err
    data = json.loads(out)
    assert data['caged'] and data['immobilizing']['p1'][0] == pytest.approx(0.2, abs=1e-12)
    across = [*GRASP[:3], GRASP[3] + 0.2, *GRASP[4:]]  # finger 2 on the other block
    code, _, err = run(capsys, 'solve', path, '--grasp', *across)
    assert code == 2 and 'different bodies' in err


def test_millimetres_file_and_grasp_give_metres(tmp_path, capsys):
    block = bundled.load('crossed_grooves')
    block.apply_scale(1000.0)
    path = tmp_path / 'block_mm.obj'
    block.export(path, digits=17)
    code, out, err = run(capsys, 'solve', path, '--units', 'mm', '--json',
                         '--grasp', *[1000.0 * v for v in GRASP])
    assert code == 0, err
    data = json.loads(out)
    assert data['object']['input_unit'] == 'mm' and data['object']['factor'] == 0.001
    assert data['immobilizing']['distance'] == pytest.approx(SIGMA_0, rel=1e-9)
    assert data['maximal']['sigma'] == pytest.approx(SIGMA_MAX, rel=1e-9)
    # --scale is the same factor given directly
    code, out, _ = run(capsys, 'solve', path, '--scale', '0.001', '--json',
                       '--grasp', *[1000.0 * v for v in GRASP])
    assert json.loads(out)['maximal']['sigma'] == pytest.approx(SIGMA_MAX, rel=1e-9)


def test_urdf_with_scale_is_a_mesh_argument(tmp_path, capsys):
    block = bundled.load('crossed_grooves')
    block.apply_scale(100.0)  # the mesh file in centimetres, the URDF scales it back
    (tmp_path / 'meshes').mkdir()
    block.export(tmp_path / 'meshes' / 'block.stl')
    (tmp_path / 'part.urdf').write_text(
        '<robot name="part"><link name="base"><collision><geometry>'
        '<mesh filename="meshes/block.stl" scale="0.01 0.01 0.01"/>'
        '</geometry></collision></link></robot>')
    code, out, err = run(capsys, 'grasps', tmp_path / 'part.urdf', '--json')
    assert code == 0, err
    (only,) = json.loads(out)['grasps']
    # STL is float32: the block's coordinates carry ~1e-7 relative rounding
    assert only['sigma_0'] == pytest.approx(SIGMA_0, rel=1e-6)
    assert only['sigma_max'] == pytest.approx(SIGMA_MAX, rel=1e-6)


def test_prepare_writes_the_solid_the_planner_uses(tmp_path, capsys):
    out_path = tmp_path / 'prepared.ply'
    code, out, err = run(capsys, 'prepare', 'grooved_pieces', '-o', out_path, '--json')
    assert code == 0, err
    data = json.loads(out)
    assert data['output'] == str(out_path)
    written = trimesh.load_mesh(out_path, process=False)
    assert written.is_watertight and written.is_winding_consistent
    # the union is the crossed-grooves block: the same volume (its notes' formula)
    assert written.volume == pytest.approx(bundled.load('crossed_grooves').volume, rel=1e-9)
    # and planning on the written file gives the same cage
    code, out, err = run(capsys, 'solve', out_path, '--grasp', *GRASP, '--json')
    assert code == 0, err
    assert json.loads(out)['maximal']['sigma'] == pytest.approx(SIGMA_MAX, abs=1e-12)


def test_save_mesh_while_solving(tmp_path, capsys):
    out_path = tmp_path / 'solid.off'
    code, _, err = run(capsys, 'solve', 'grooved_pieces', '--save-mesh', out_path)
    assert code == 0, err
    written = trimesh.load_mesh(out_path, process=False)
    assert np.isclose(written.volume, bundled.load('crossed_grooves').volume, rtol=1e-9)


def test_a_refused_object_names_the_step(tmp_path, capsys):
    path = tmp_path / 'cup.ply'
    trimesh.Trimesh(*ragged_cup(), process=False).export(path)
    code, _, err = run(capsys, 'solve', path, '--grasp', 0.04, 0, 0, -0.04, 0, 0)
    assert code == 2 and 'holes:' in err
