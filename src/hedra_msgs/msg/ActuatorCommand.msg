# Direct targets for named actuators (e.g. the gripper motor), followed by the driver
# while it is enabled. Arrays other than names/targets may be empty (use defaults) or
# hold one value per name.

uint8 KIND_REST_LENGTH=0  # targets are cable rest lengths, m
uint8 KIND_COUNTS=1       # targets are raw motor encoder counts

# Stamp: when the command was issued (the driver rejects stale commands).
std_msgs/Header header
string[] names        # actuator names as in the driver's calibration (e.g. "a0", "gripper")
float64[] targets     # m for KIND_REST_LENGTH, counts for KIND_COUNTS
uint8 kind            # KIND_REST_LENGTH or KIND_COUNTS
float64[] max_speeds  # m/s (KIND_REST_LENGTH) or counts/s (KIND_COUNTS); empty = driver default
float64[] max_currents  # A, motor current limit; empty = driver default
