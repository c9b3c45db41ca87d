# A rigid object to be caged: a closed triangle mesh.
std_msgs/Header header   # frame_id: the frame the vertices are expressed in; stamp: when the mesh was valid
string id                # caller's name for the object (used as the cache key of the planner)
shape_msgs/Mesh mesh     # triangles and vertices; vertex coordinates in metres, in header.frame_id
