# One caging set: the grasps connected to the immobilizing grasp while the finger
# opening stays in [min_opening, max_opening), and the grasp where it is punctured.
uint8 INITIAL=0        # the first (tightest) caging set around the immobilizing grasp
uint8 INTERMEDIATE=1   # a caging set between the initial and the maximal one
uint8 MAXIMAL=2        # the largest caging set: the object escapes just above its max_opening

uint8 kind                          # one of INITIAL, INTERMEDIATE, MAXIMAL
float64 min_opening                 # smallest finger opening in the set (sigma_0), metres
float64 max_opening                 # finger opening at which the set is punctured (sigma, exclusive), metres
FingerPair puncture                 # the critical grasp at max_opening where the set opens up
FingerPair[] immobilizing_grasps    # immobilizing grasps (local minima of the opening) in the set, positions in metres
