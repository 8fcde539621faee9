# Cable rest lengths that hold the end-effector at one goal pose, as computed by the IK.
# Published for every goal, successful or not. A consumer moves motors only when
# status == OK; for any other status the arrays may be empty or a best effort that
# must never be sent to motors.

uint8 OK=0            # taut static equilibrium found at the goal
uint8 UNREACHABLE=1   # goal outside the workspace; arrays hold the nearest reachable pose
uint8 INFEASIBLE=2    # no equilibrium with every cable taut (arrays empty)
uint8 INVALID_GOAL=3  # NaN/inf, wrong frame or bad quaternion (arrays empty)
uint8 SOLVER_ERROR=4  # the QP solver failed (arrays empty)

# Stamp: when the solution was computed; frame_id: hedra_base.
std_msgs/Header header
# The goal pose this command answers, as received.
geometry_msgs/PoseStamped goal

# Every cable, in the model's global cable order (spec: j{k}_s*, j{k}_v*/a*).
string[] cable_names
float64[] cable_rest_lengths   # m, l0 = l - f/K, one per cable_names entry
float64[] cable_tensions       # N, one per cable_names entry

# Every actuator (motor + the clustered cable it winds), in profile order.
string[] actuator_names
float64[] actuator_rest_lengths  # m, clustered L0 = sum(l_s) - f/K_a
float64[] actuator_tensions      # N, the common tension along the actuator's route

uint8 status            # one of the constants above
string message          # human-readable reason when status != OK
float64 solve_time      # s, wall time of pose -> configuration -> QP -> rest lengths
float64 equilibrium_residual  # N, largest |A q - p| over the free nodes' equations
# End-effector pose (frame hedra_base) the solution predicts; equals the goal when OK.
geometry_msgs/Pose predicted_ee_pose
