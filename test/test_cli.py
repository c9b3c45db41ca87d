"""The command line contract: ``cage-planner solve | meshes | demo``."""

import json

import numpy as np
import pytest
import trimesh

from cage_planner.app import cli
from cage_planner.core import count_nodes
from cage_planner.objects import bundled as bundled_meshes

CONTRACT_KEYS = {"caged", "requested", "immobilizing", "initial", "intermediate", "maximal",
                 "escape", "steps", "nodes_evaluated", "nodes_total", "seconds"}


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_solve_json_contract(capsys):
    p1, p2 = bundled_meshes.BUNDLED["crossed_grooves"].demo_grasp
    code, out, err = run(capsys, "solve", "crossed_grooves", "--grasp", *map(str, p1 + p2), "--json")
    assert code == 0, err
    data = json.loads(out)
    assert CONTRACT_KEYS <= data.keys()
    assert data["caged"] is True
    assert set(data["requested"]) == {"p1", "p2", "distance"}
    assert data["immobilizing"]["distance"] == pytest.approx(0.022)
    assert data["immobilizing"]["features"][0].startswith("edge ")
    for key in ("initial", "maximal"):
        assert {"sigma", "puncture", "immobilizing"} <= data[key].keys()
        assert {"p1", "p2", "distance", "features"} <= data[key]["puncture"].keys()
    assert data["maximal"]["sigma"] == pytest.approx(0.030)
    assert isinstance(data["intermediate"], list)
    assert data["nodes_evaluated"] > 0
    assert data["nodes_total"] is None  # the O(n^2) count is not the default


def test_nodes_total_only_with_count(capsys):
    p1, p2 = bundled_meshes.BUNDLED["crossed_grooves"].demo_grasp
    grasp = ["--grasp", *map(str, p1 + p2), "--json"]
    _, out, _ = run(capsys, "solve", "crossed_grooves", *grasp, "--count")
    counted = json.loads(out)
    poly = cli.load_mesh("crossed_grooves")[0]
    # the count is the whole graph: count_nodes's total, larger than the explored part
    assert counted["nodes_total"] == count_nodes(poly)["total"]
    assert counted["nodes_total"] > counted["nodes_evaluated"]
    # --no-count is still accepted (old scripts) and changes nothing
    code, out, _ = run(capsys, "solve", "crossed_grooves", *grasp, "--no-count")
    assert code == 0 and json.loads(out)["nodes_total"] is None


def test_not_caged_is_an_answer_with_exit_0(capsys):
    code, out, _ = run(capsys, "solve", "convex_generic", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["caged"] is False
    assert data["immobilizing"] is None and data["initial"] is None and data["maximal"] is None
    assert data["intermediate"] == []


def test_solve_a_mesh_file_with_plot(capsys, tmp_path):
    mesh = bundled_meshes.load("pocket_block")
    path = tmp_path / "part.stl"
    mesh.export(path)
    p1, p2 = bundled_meshes.BUNDLED["pocket_block"].demo_grasp
    plot = tmp_path / "fig3.png"
    code, out, err = run(capsys, "solve", str(path), "--grasp", *map(str, p1 + p2),
                         "--plot", str(plot))
    assert code == 0, err
    assert "immobilizing grasp reached by squeezing" in out
    assert "maximal caging set" in out or "initial caging set" in out
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_grasps_ranks_the_immobilizing_grasps(capsys):
    code, out, err = run(capsys, "grasps", "ring", "--json")
    assert code == 0, err
    grasps = json.loads(out)["grasps"]
    robustness = [g["robustness"] for g in grasps]
    assert robustness and robustness == sorted(robustness, reverse=True)
    for g in grasps:
        assert g["robustness"] == pytest.approx(g["sigma_max"] - g["sigma_0"])
    code, out, _ = run(capsys, "grasps", "ring", "--top", "2")
    assert code == 0 and out.count("sigma_0") == 2
    code, out, _ = run(capsys, "grasps", "crossed_grooves")
    assert "1 immobilizing grasp(s)" in out and "edge" in out
    code, _, err = run(capsys, "grasps", "ring", "--top", "0")
    assert code == 2 and "--top" in err


def test_meshes_lists_every_bundled_mesh(capsys):
    code, out, _ = run(capsys, "meshes")
    assert code == 0
    for name in bundled_meshes.names():
        assert name in out


@pytest.mark.parametrize("argv, message", [
    (["solve", "no_such_mesh"], "neither a mesh file nor a bundled mesh"),
    (["solve", "crossed_grooves", "--grasp", "0", "0", "5", "0", "0", "-5"], "from the surface"),
    (["solve", "crossed_grooves", "--grasp", "nan", "0", "0", "0", "0", "0"], "NaN"),
])
def test_errors_go_to_stderr_with_exit_2(capsys, argv, message):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert message in err


def test_file_needs_a_grasp(capsys, tmp_path):
    path = tmp_path / "box.obj"
    trimesh.creation.box((1, 1, 1)).export(path)
    code, _, err = run(capsys, "solve", str(path))
    assert code == 2 and "--grasp" in err


def test_bad_mesh_file_is_a_clear_error(capsys, tmp_path):
    box = trimesh.creation.box((1, 1, 1))
    path = tmp_path / "open.ply"
    trimesh.Trimesh(box.vertices, box.faces[:-1], process=False).export(path)
    code, _, err = run(capsys, "solve", str(path), "--grasp", "0", "0", "0.5", "0", "0", "-0.5")
    assert code == 2 and "not a closed 2-manifold" in err


def test_demo_prints_sets_and_writes_the_plot(capsys, tmp_path):
    plot = tmp_path / "demo.png"
    code, out, err = run(capsys, "demo", "--plot", str(plot))
    assert code == 0, err
    assert bundled_meshes.default_name() in out and plot.exists()
    assert np.isfinite(float(out.split("search: ")[1].split(" steps")[0]))


def test_solve_reports_the_depth_and_flags_a_shallow_cage(capsys):
    shape = bundled_meshes.CROSSED_GROOVES
    depth = shape.sigma_max - shape.sigma_0  # 8 mm, by hand (CrossedGrooves.sigma_max)
    grasp = ["--grasp", *map(str, shape.demo_grasp()[0] + shape.demo_grasp()[1])]
    _, out, _ = run(capsys, "solve", "crossed_grooves", *grasp, "--json")
    data = json.loads(out)
    assert data["depth"] == pytest.approx(depth) and data["shallow"] is False
    scale = cli.load_mesh("crossed_grooves")[0].scale
    above = str(2 * depth / scale)  # a minimum of twice the depth: flagged, still caged
    _, out, _ = run(capsys, "solve", "crossed_grooves", *grasp, "--json", "--min-depth", above)
    data = json.loads(out)
    assert data["caged"] is True and data["shallow"] is True
    _, out, _ = run(capsys, "solve", "crossed_grooves", *grasp, "--min-depth", above)
    assert "SHALLOW" in out
    _, out, _ = run(capsys, "solve", "crossed_grooves", *grasp)
    assert "cage depth" in out and "SHALLOW" not in out


def test_grasps_min_depth_is_relative_to_the_size(capsys):
    shape = bundled_meshes.CROSSED_GROOVES
    relative = (shape.sigma_max - shape.sigma_0) / cli.load_mesh("crossed_grooves")[0].scale
    _, out, _ = run(capsys, "grasps", "crossed_grooves", "--json",
                    "--min-depth", str(0.5 * relative))
    assert len(json.loads(out)["grasps"]) == 1
    _, out, _ = run(capsys, "grasps", "crossed_grooves", "--json",
                    "--min-depth", str(2 * relative))
    assert json.loads(out)["grasps"] == []
    code, _, err = run(capsys, "grasps", "crossed_grooves", "--min-depth", "-1")
    assert code == 2 and "--min-depth" in err


def test_grasps_text_points_paste_back_into_solve(capsys):
    code, out, _ = run(capsys, "grasps", "ring", "--top", "1")
    assert code == 0
    points = out.split("--grasp ")[1].split()[:6]
    _, best, _ = run(capsys, "grasps", "ring", "--top", "1", "--json")
    grasp = json.loads(best)["grasps"][0]["grasp"]
    # repr digits: the printed points are the grasp's floats exactly
    assert [float(v) for v in points] == grasp["p1"] + grasp["p2"]
    code, out, err = run(capsys, "solve", "ring", "--grasp", *points, "--json")
    assert code == 0, err
    assert json.loads(out)["immobilizing"]["distance"] == grasp["distance"]


def test_grasps_json_counts_duplicates(capsys):
    _, out, _ = run(capsys, "grasps", "crossed_grooves", "--json")
    (only,) = json.loads(out)["grasps"]
    assert only["duplicates"] == 0
    scale = cli.load_mesh("crossed_grooves")[0].scale
    assert only["relative_robustness"] == pytest.approx(only["robustness"] / scale)


def test_grasps_time_limit_is_partial_with_exit_0(capsys):
    code, out, _ = run(capsys, "grasps", "dimpled_dumbbell", "--json", "--time-limit", "0")
    assert code == 0
    data = json.loads(out)
    assert data["partial"] is True and data["grasps"] == []
    code, out, _ = run(capsys, "grasps", "dimpled_dumbbell", "--time-limit", "0")
    assert code == 0 and "partial" in out
    _, out, _ = run(capsys, "grasps", "crossed_grooves", "--json")
    assert json.loads(out)["partial"] is False
