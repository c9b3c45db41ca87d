"""
The objects the planner is shown: bundled meshes and mesh generators, one home.

:mod:`bundled` holds the named objects with known cages (the CLI's and the
demo's meshes), :mod:`families` the benchmark shapes at any resolution, and
:mod:`test_solids` exact-coordinate CAD-like parts built from polygons (the
tunnel brackets of the tests). Each returns plain arrays or a
:class:`trimesh.Trimesh`; none imports ROS, and the caging core does not
import this package.
"""
