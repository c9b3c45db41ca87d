# Parameters of the cage_planner node (ROS 2 parameter file).
cage_planner:
  ros__parameters:
    surface_tolerance: 1.0e-6   # contact tolerance, relative to the object's size
    cache_size: 16              # objects (meshes and their caging graphs) kept in memory
    time_limit: 30.0            # seconds allowed for one query
    marker_scale: 0.01          # metres: size of the visualization markers
    qos_depth: 10               # history depth of publishers and subscriptions
    default_frame: "world"      # frame_id used when a request carries none
