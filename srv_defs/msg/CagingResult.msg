# The answer to one caging query: what cage_planner.core.plan_cage returned.
string REQUEST_IN_INITIAL="initial"            # values of request_in
string REQUEST_IN_INTERMEDIATE="intermediate"
string REQUEST_IN_MAXIMAL="maximal"

std_msgs/Header header                # frame_id of every point below; stamp: when the result was computed
string object_id                      # id of the ObjectMesh the result is about
bool caged                            # true when squeezing from the requested placement ends in an immobilizing grasp
FingerPair grasp                      # that immobilizing grasp (its opening is sigma_0), positions in metres
FingerPair requested                  # the finger placement asked about, projected on the surface, metres
CagingSet initial                     # the first (tightest) caging set around grasp; need not hold the requested opening
CagingSet[] intermediate              # caging sets between initial and maximal, in increasing opening
CagingSet maximal                     # the maximal caging set (the initial one again when there is one puncture)
FingerPair escape                     # the escape: the node at opening 0, where the fingers meet; default when none
uint32 steps                          # pops of the search, the closed-list length; 0 when the squeeze alone met the escape
uint64 nodes_evaluated                # caging-graph nodes evaluated by the search
uint64 nodes_total                    # caging-graph nodes in the whole graph; 0 when not counted
float64[] closed_list_openings        # finger openings of the closed-list nodes in the order they were closed, metres
float64 planning_time                 # wall-clock planning time, seconds
string request_in                     # kind of the tightest caging set holding the requested opening; "" for none
uint64 pairs_evaluated                # candidate feature pairs put through a closed form (with repeats)
uint32[] immobilizing_steps           # positions in closed_list_openings of the immobilizing grasps
uint32[] puncture_steps               # positions in closed_list_openings of the puncture grasps
Tunnel[] tunnels                      # tunnel curves added at false immobilizing grasps
FingerPair[] escape_path               # the search tree's path (parents of the closed list) from the immobilizing grasp over the maximal puncture to the escape; empty when the search did not escape
