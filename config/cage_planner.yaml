# Parameters of the cage_planner node (ROS 2 parameter file).
# The node reads these values as its parameter defaults (source tree first,
# then <prefix>/share/cage_planner/cage_planner.yaml); --ros-args
# --params-file FILE or -p name:=value override them. docs/ros.md describes
# each one; read-only ones are fixed once the node has started.
cage_planner:
  ros__parameters:
    surface_tolerance: 1.0e-6   # finger points count as on the surface within this fraction of the object's size (twice its largest vertex distance from the vertex centroid)
    cache_size: 16              # objects (validated meshes) kept by id, least recently used evicted (read-only)
    time_limit: 30.0            # seconds for one request from its arrival (queue wait included), enforced by the node; 0 disables the limit
    marker_scale: 0.01          # metres (absolute): finger sphere diameter on caging_markers; lines are a quarter of it wide
    qos_depth: 10               # history depth of the objects subscription and of caging_results (read-only)
    default_frame: "world"      # frame_id of results and markers when an ObjectMesh header has none
    all_tunnels: false          # find every false immobilizing grasp first (O(n^2)); false: tunnels where the search meets them
    worker_processes: 2         # processes that run queries in parallel, more wait in a queue; 0: threads of the node process (read-only)
    min_cage_depth: 0.0         # metres: shallower cages are not cages to rely on (action: shallow; find: left out); 0 = 1e-4 of the object's size
