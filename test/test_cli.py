"""The command line contract: ``cage-planner solve | meshes | demo``."""

import json

import pytest
import trimesh

from cage_planner.app import cli, report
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


def test_a_missing_face_is_filled_and_said(capsys, tmp_path):
    # one triangle of a box missing: a planar hole, filled by the object pipeline
    box = trimesh.creation.box((1, 1, 1))
    path = tmp_path / "open.ply"
    trimesh.Trimesh(box.vertices, box.faces[:-1], process=False).export(path)
    code, out, err = run(capsys, "solve", str(path), "--grasp", "0", "0", "0.5", "0", "0", "-0.5")
    assert code == 0, err
    assert "pipeline: holes: filled a planar hole in shell 0: boundary of 3 edges" in out


def test_unreadable_mesh_file_is_a_clear_error(capsys, tmp_path):
    path = tmp_path / "garbage.stl"
    path.write_bytes(b"solid nothing\nthis is not an stl\n")
    code, _, err = run(capsys, "solve", str(path), "--grasp", "0", "0", "0.5", "0", "0", "-0.5")
    assert code == 2 and "cage-planner: error:" in err and str(path) in err


def _grasp(d, features=("vertex 0", "vertex 1")):
    return {"p1": [0.0, 0.0, d / 2], "p2": [0.0, 0.0, -d / 2], "distance": d,
            "features": list(features), "contact_type": "vertex-vertex"}


def _set(sigma, n_immobilizing):
    return {"sigma": sigma, "sigma_0": 0.01, "puncture": _grasp(sigma, ("edge 3", "face 4")),
            "immobilizing": [_grasp(0.01)] * n_immobilizing}


def _four_sets(opening, request_in):
    """A result in the JSON form with initial, two intermediate and a maximal set."""
    return {"caged": True, "requested": _grasp(opening), "immobilizing": _grasp(0.01),
            "initial": _set(0.02, 1), "intermediate": [_set(0.03, 2), _set(0.04, 3)],
            "maximal": _set(0.05, 4), "escape": None, "request_in": request_in,
            "steps": 9, "nodes_evaluated": 20, "pairs_evaluated": 30, "nodes_total": 80,
            "seconds": 0.5, "closed_list_openings": [], "puncture_steps": [],
            "immobilizing_steps": [], "tunnels": []}


def test_text_names_every_caging_set_by_its_kind():
    lines = report.format_result(_four_sets(0.035, "intermediate"), "object: x").splitlines()
    assert lines[0] == "object: x"
    assert [line.split(":")[0] for line in lines if " caging set: openings" in line] == [
        "initial caging set", "intermediate caging set", "intermediate caging set",
        "maximal caging set"]
    assert "initial caging set: openings [0.01, 0.02)  1 immobilizing grasp(s); puncture " \
        "edge 3 - face 4, opening 0.02, fingers at 0.0 0.0 0.01  0.0 0.0 -0.01" in lines
    assert "maximal caging set: openings [0.01, 0.05)  4 immobilizing grasp(s); puncture " \
        "edge 3 - face 4, opening 0.05, fingers at 0.0 0.0 0.025  0.0 0.0 -0.025" in lines
    # the set holding the request is the core's request_in: the second intermediate one
    assert lines[-3] == "your grasp at opening 0.035 is inside the intermediate caging set " \
        "(sigma = 0.04)"
    # depth = maximal sigma - sigma_0 of the immobilizing grasp: 0.05 - 0.01 (_four_sets)
    assert lines[-2] == "cage depth (sigma_max - sigma_0): 0.04"
    assert lines[-1] == "search: 9 steps, 20 nodes evaluated of 80 (25.00%), 0.500 s"


def test_text_of_a_request_above_sigma_max():
    lines = report.format_result(_four_sets(0.06, None)).splitlines()
    assert lines[-3] == "your grasp at opening 0.06 is at or above sigma_max = 0.05: not " \
        "caged at this opening (the object can escape before the fingers close)"


def test_text_points_paste_back_into_solve(capsys):
    code, text, err = run(capsys, "solve", "pocket_block")
    assert code == 0, err
    code, out, err = run(capsys, "solve", "pocket_block", "--json")
    data = json.loads(out)
    line, = [line for line in text.splitlines() if line.startswith("immobilizing grasp")]
    numbers = line.split("fingers at ")[1].split()
    assert [float(v) for v in numbers] == data["immobilizing"]["p1"] + data["immobilizing"]["p2"]
    # asked at the immobilizing grasp itself, the planner finds that grasp again
    code, out, err = run(capsys, "solve", "pocket_block", "--grasp", *numbers, "--json")
    assert code == 0, err
    again = json.loads(out)
    assert again["requested"]["p1"] + again["requested"]["p2"] == [float(v) for v in numbers]
    assert again["immobilizing"] == data["immobilizing"]
    assert again["maximal"]["sigma"] == data["maximal"]["sigma"]


def test_demo_prints_what_solve_prints_and_writes_the_plot(capsys, tmp_path):
    # The demo formats the ROS response with the CLI's formatter: apart from the
    # object line and the timing, its text is solve's (nodes_total: neither counts).
    name = bundled_meshes.default_name()
    plot = tmp_path / "demo.png"
    code, demo, err = run(capsys, "demo", "--plot", str(plot))
    assert code == 0, err
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, solve, err = run(capsys, "solve", name, "--no-count")
    assert code == 0, err
    demo, solve = demo.splitlines(), solve.splitlines()
    body = solve[1:-1]
    start = demo.index(body[0])
    assert demo[start:start + len(body)] == body
    assert demo[start + len(body)].rsplit(", ", 1)[0] == solve[-1].rsplit(", ", 1)[0]
    assert demo[start + len(body)].startswith("search: 19 steps, ")
    assert f"result received on 'caging_results': object_id {name!r}, caged True, " \
        "19 closed-list openings" in demo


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
    points = out.split("fingers at ")[1].split()[:6]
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


def test_grasps_time_limit_is_partial_with_exit_0(capsys, tmp_path):
    # the limit covers preparing the object too: a scan-like 5,120-face blob passes the
    # pipeline in a fraction of a second, its enumeration (2,116 minima) takes seconds
    import numpy as np
    mesh = trimesh.creation.icosphere(subdivisions=4)
    mesh.vertices *= 1 + np.random.default_rng(3).uniform(-0.02, 0.02, len(mesh.vertices))[:, None]
    path = tmp_path / "blob.obj"
    mesh.export(path, digits=17)
    code, out, _ = run(capsys, "grasps", str(path), "--json", "--time-limit", "1.5")
    assert code == 0
    data = json.loads(out)
    assert data["partial"] is True
    code, out, _ = run(capsys, "grasps", str(path), "--time-limit", "1.5")
    assert code == 0 and "partial" in out
    _, out, _ = run(capsys, "grasps", "crossed_grooves", "--json")
    assert json.loads(out)["partial"] is False


def test_a_time_limit_too_short_to_prepare_the_object_is_an_error(capsys, tmp_path):
    # no partial answer without the object: exit 2, naming the step and the limit (a
    # file: a bundled solid in metres is built without the pipeline, validated already)
    paths = []
    for name in ("dimpled_dumbbell", "crossed_grooves"):
        paths.append(tmp_path / f"{name}.ply")
        bundled_meshes.load(name).export(paths[-1])
    grasp = [str(v) for p in bundled_meshes.BUNDLED["crossed_grooves"].demo_grasp for v in p]
    for command in (["grasps", str(paths[0])], ["solve", str(paths[1]), "--grasp", *grasp]):
        code, _, err = run(capsys, *command, "--time-limit", "0")
        assert code == 2
        assert "validate: exceeded the time limit of 0 s" in err
