# HEDRA prototype drive-train calibration, read by driver_node (parameter calibration_file).
# Format: hedra.calibration/1 -- see hedra_driver/mapping.py and README.md for the formula:
#   counts = zero_offset + direction * (rest_length_at_zero - L0) * counts_per_metre
#   counts_per_metre = gear_ratio * counts_per_motor_rev * {x1: 1, x2: 2, x4: 4}[counting_mode]
#                      / (2 * pi * pulley_radius)
# Winding the cable (counts increasing for direction +1) shortens the rest length L0.
#
# Fields per actuator (units; "PLACEHOLDER" = not measured yet, calibrate on the robot):
#   motor                 board motor index (0 ... 63), unique
#   pulley_radius         m, effective winding radius (cable centre line)     PLACEHOLDER
#   gear_ratio            motor revolutions per pulley revolution (Pololu 20D: 156)
#   counts_per_motor_rev  encoder counts per motor revolution per channel (20)
#   counting_mode         x1 | x2 | x4, the edges the board counts            PLACEHOLDER
#   direction             +1 if positive counts wind (shorten) the cable, else -1  PLACEHOLDER
#   zero_offset           counts, board reading in the reference configuration (0 after ~/home)
#   rest_length_at_zero   m, the actuator's rest length in the reference configuration
#                         (the IK's reference solution; clustered L0 of the route: 0.2856 m
#                         for a0..a2 from hedra_ik's prototype profile, upright)   PLACEHOLDER
#   min_rest_length, max_rest_length   m, travel limits (or give min_counts / max_counts)
#   max_cable_speed       m/s, rest-length rate limit the driver applies           PLACEHOLDER
#   tension_per_amp       N/A, effort estimate: tension = (|I| - free_current) * tension_per_amp
#                         (= motor torque constant * gear_ratio * efficiency / radius) PLACEHOLDER
#   free_current          A, current drawn with no cable load                      PLACEHOLDER
#   max_current           A, current limit sent to the board (SET_LIMITS)
#   command               cable (default): a /hedra/cable_command must name it; actuator: only
#                         /hedra/actuator_command moves it (e.g. the gripper)
schema: hedra.calibration/1
actuators:
  a0:
    motor: 0
    pulley_radius: 0.006
    gear_ratio: 156
    counts_per_motor_rev: 20
    counting_mode: x1
    direction: 1
    zero_offset: 0
    rest_length_at_zero: 0.2856
    min_rest_length: 0.22
    max_rest_length: 0.34
    max_cable_speed: 0.03
    tension_per_amp: 29.0
    free_current: 0.05
    max_current: 1.5
  a1:
    motor: 1
    pulley_radius: 0.006
    gear_ratio: 156
    counts_per_motor_rev: 20
    counting_mode: x1
    direction: 1
    zero_offset: 0
    rest_length_at_zero: 0.2856
    min_rest_length: 0.22
    max_rest_length: 0.34
    max_cable_speed: 0.03
    tension_per_amp: 29.0
    free_current: 0.05
    max_current: 1.5
  a2:
    motor: 2
    pulley_radius: 0.006
    gear_ratio: 156
    counts_per_motor_rev: 20
    counting_mode: x1
    direction: 1
    zero_offset: 0
    rest_length_at_zero: 0.2856
    min_rest_length: 0.22
    max_rest_length: 0.34
    max_cable_speed: 0.03
    tension_per_amp: 29.0
    free_current: 0.05
    max_current: 1.5
  gripper:
    # Gripper cable on a 5 mm spool (hedra_gripper geometry): counts 0 = fully open, the
    # rest length is the free cable length, 20 mm of pull closes the jaws.
    motor: 3
    command: actuator
    pulley_radius: 0.005
    gear_ratio: 156
    counts_per_motor_rev: 20
    counting_mode: x1
    direction: 1
    zero_offset: 0
    rest_length_at_zero: 0.10
    min_rest_length: 0.08
    max_rest_length: 0.10
    max_cable_speed: 0.02
    tension_per_amp: 35.0
    free_current: 0.08
    max_current: 1.0
