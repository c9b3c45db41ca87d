# One tunnel curve the planner added at a false immobilizing grasp (paper Section IX.E):
# a finger retracts from a contact-space local minimum that free space does not hold.
FingerPair start              # the false immobilizing grasp the curve starts at
FingerPair end                # the grasp the curve ends at (the fingers meet there when fingers_meet)
uint8 moved_finger            # the finger that retracted: 1 or 2, numbered as in start
bool fingers_meet             # true when the fingers met during the retraction (no hit)
geometry_msgs/Point[<=1] hit  # where the retracted finger hit the object, metres; empty when fingers_meet
