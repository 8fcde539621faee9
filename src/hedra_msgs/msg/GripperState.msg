# State of the cable-driven three-jaw gripper, published by the gripper node.

uint8 STATE_UNKNOWN=0   # no data from the driver yet
uint8 STATE_OPEN=1      # at rest, jaws open
uint8 STATE_CLOSING=2   # moving toward a goal aperture
uint8 STATE_HOLDING=3   # goal aperture reached and held
uint8 STATE_STALLED=4   # stopped on an object before the goal (object grasped)
uint8 STATE_OPENING=5   # releasing
uint8 STATE_RELEASED=6  # released after a grasp, jaws open
uint8 STATE_FAULT=7     # driver disabled, faulted or gone

std_msgs/Header header
float64 aperture        # m, distance between a fingertip and the gripper axis
float64 effort          # N, cable tension estimated from motor current
bool object_detected    # true while stalled on or holding an object
uint8 state             # STATE_* above
string state_name       # the state's name, for humans
