# Two point fingers and the features of the object they touch.
geometry_msgs/Point finger1  # position of the first finger, metres, in header.frame_id of the enclosing message
geometry_msgs/Point finger2  # position of the second finger, metres, in header.frame_id of the enclosing message
float64 opening              # the finger opening |finger2 - finger1|, metres
string contact_type          # pair of contacted feature kinds, e.g. "vertex-face", "edge-edge"; "" when not in contact
string feature1_kind         # kind of feature touched by finger1: "vertex", "edge", "face" or "" (free)
uint32 feature1_index        # index of that feature in the object mesh (vertex, edge or triangle index)
string feature2_kind         # kind of feature touched by finger2: "vertex", "edge", "face" or "" (free)
uint32 feature2_index        # index of that feature in the object mesh (vertex, edge or triangle index)
