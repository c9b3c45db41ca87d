# The answer to one caging query.
std_msgs/Header header                # frame_id of every point below; stamp: when the result was computed
string object_id                      # id of the ObjectMesh the result is about
bool caged                            # true when the requested finger placement cages the object
FingerPair grasp                      # the immobilizing grasp the fingers squeeze to, positions in metres
FingerPair requested                  # the finger placement asked about, positions in metres
CagingSet initial                     # caging set containing the requested placement
CagingSet[] intermediate              # caging sets passed between initial and maximal, in increasing opening
CagingSet maximal                     # the maximal caging set
FingerPair escape                     # the grasp at which the object escapes (puncture of the maximal set), metres
uint32 steps                          # number of search steps (caging sets visited)
uint64 nodes_evaluated                # caging-graph nodes evaluated by the search
uint64 nodes_total                    # caging-graph nodes in the whole graph
float64[] closed_list_openings        # finger openings of the closed-list nodes in the order they were closed, metres
float64 planning_time                 # wall-clock planning time, seconds
