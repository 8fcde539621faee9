# HEDRA prototype drive train (the real robot), read by driver_node (calibration_file) when
# bringup runs the prototype config.  Format hedra.calibration/1 of hedra_driver
# (hedra_driver/mapping.py; every field is explained in src/hedra_driver/config/
# calibration.yaml):
#   counts = zero_offset + direction * (rest_length_at_zero - L0) * counts_per_metre
#   counts_per_metre = gear_ratio * counts_per_motor_rev * {x1: 1, x2: 2, x4: 4}[counting_mode]
#                      / (2 * pi * pulley_radius)
# Differences from the driver's example file: rest_length_at_zero of a0 a1 a2 is the IK's
# clustered rest length L0 of the reference (upright) configuration of the prototype
# profile (hedra-ik solve --profile prototype --bend-deg 0 --bend-dir-deg 0: 0.2856 m),
# so that ~/home in the reference pose makes counts 0 mean exactly that.
# Sources: spec = docs/model.md "Prototype drive train" (Pololu 20D 156:1, 20 counts per
# motor revolution); PLACEHOLDER = not measured yet: measure on the robot and edit here.
schema: hedra.calibration/1
actuators:
  a0:
    motor: 0                    # board motor index
    pulley_radius: 0.006        # m, PLACEHOLDER (winding radius at the cable centre line)
    gear_ratio: 156             # spec: Pololu 20D 156:1
    counts_per_motor_rev: 20    # spec: magnetic encoder, 20 counts per motor revolution
    counting_mode: x1           # PLACEHOLDER: the edges the firmware counts
    direction: 1                # PLACEHOLDER: +1 when positive counts wind the cable
    zero_offset: 0              # counts in the reference pose; 0 after ~/home
    rest_length_at_zero: 0.2856 # m, IK reference L0 of a0 (prototype profile)
    min_rest_length: 0.22       # m, travel limit (driver's example, PLACEHOLDER)
    max_rest_length: 0.34       # m, travel limit (driver's example, PLACEHOLDER)
    max_cable_speed: 0.03       # m/s, rate limit, PLACEHOLDER
    tension_per_amp: 29.0       # N/A = kt * gear_ratio * efficiency / radius, PLACEHOLDER
    free_current: 0.05          # A without cable load, PLACEHOLDER
    max_current: 1.5            # A, limit sent to the board (Pololu 20D 12 V stall ~1.6 A)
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
    # Gripper cable on a 5 mm spool (hedra_gripper's gripper.yaml): counts 0 = fully open,
    # the rest length is the free cable length, 20 mm of pull closes the jaws.
    motor: 3
    command: actuator           # moved by /hedra/actuator_command only (gripper_node)
    pulley_radius: 0.005        # m (gripper.yaml drive.spool_radius, assumed)
    gear_ratio: 156
    counts_per_motor_rev: 20
    counting_mode: x1
    direction: 1
    zero_offset: 0
    rest_length_at_zero: 0.10   # m, = gripper_node open_position
    min_rest_length: 0.08       # m, fully closed (20 mm of pull)
    max_rest_length: 0.10       # m, fully open
    max_cable_speed: 0.02       # m/s
    tension_per_amp: 35.0       # N/A (gripper.yaml drive, = gripper_node effort_per_amp)
    free_current: 0.08          # A (= gripper_node free_current)
    max_current: 1.0            # A
