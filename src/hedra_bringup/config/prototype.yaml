# HEDRA bringup config "prototype": the paper's physical robot (70 mm tetrahedra, three
# clustered helical actuators a0 a1 a2, passive saddle and v1/v3/v5 rim cables, the
# three-jaw gripper on motor 3), on the real board (hedra-bringup --hardware real) or the
# mock board (--hardware mock, 4 motors).  ROS 2 parameters-file format: one section per
# node, every parameter the node declares.  SI units (m, kg, N, N/m, rad, s, A, Hz).
# Sources: "spec" = docs/model.md (its table of robot models), "paper" = the HEDRA paper,
# "ik"/"driver"/"gripper" = the default of that package's code, "bringup" = chosen here.
# The built-in hedra_ik profile "prototype" selects the underactuated (forward-statics) IK:
# only a0 a1 a2 move, the passive cables keep their as-built rest lengths, and a pose goal
# three cables cannot reach (e.g. an independent twist) is UNREACHABLE and moves nothing.
# Loaded by hedra-bringup and launch/hedra.launch.py; test/test_configs.py checks the keys.

ik_node:
  ros__parameters:
    profile: prototype          # built-in base profile of hedra_ik; the keys below override it
    n_bodies: 6                 # rigid tetrahedra incl. the fixed base (spec: 5 platforms + ee)
    topology: nine              # cable topology: the paper's C_s matrix (spec)
    actuation: prototype        # actuators a0 a1 a2, helical through every body (spec)
    module_twist: 1.0471975511965976  # rad, +pi/3 between bodies (spec; nine needs +-pi/3)
    r: 0.04041451884327381      # m, 0.07/sqrt(3): 70 mm triangle edge (spec, paper)
    h: 0.05148                  # m, body height apex -> top triangle (spec, paper)
    nested_ratio: 0.8           # apex spacing / h (spec: Friesen tetra-spine demo)
    k_rim: 10000.0              # N/m effective, PLACEHOLDER to calibrate (spec)
    k_saddle: 50000.0           # N/m effective, PLACEHOLDER to calibrate (spec)
    k_axial: 10000.0            # N/m, axial cables of topology six (unused by nine) (ik)
    q_min: 100.0                # N/m, least force density, ~5 N pretension (spec, placeholder)
    max_tension: 0.0            # N, largest cable tension, 0 = no limit (ik)
    l0_min: 0.0                 # m, least rest length, 0 = no limit (ik)
    min_actuator_tension: 2.0   # N, an OK goal keeps every actuator this taut (ik)
    k_active: 0.0               # N/m, actuator cable segments; 0 = that of their kind (ik)
    body_mass: 0.014            # kg per 3D-printed tetrahedron (spec, paper: 14 g)
    payload_mass: 0.54          # kg: camera 260 g + gripper 280 g (spec, paper)
    gravity: [0.0, 0.0, -9.81]  # m/s^2 in hedra_base (spec)
    limits:
      max_bend: 1.5707963267948966   # rad, 90 deg total bend (spec; paper reports 76 deg)
      max_twist: 0.5235987755982988  # rad, 30 deg total axial twist (spec)
      min_contraction: 0.0           # fraction of the apex spacing (spec)
      max_contraction: 0.3           # fraction of the apex spacing (spec)
    tolerances:
      position: 1.0e-06         # m, a goal farther than this from the policy is UNREACHABLE (ik)
      orientation: 1.0e-06      # rad, same for the orientation (ik)
      residual: 1.0e-09         # N, largest accepted equilibrium residual (ik)
      goal_position: 0.001      # m, a goal's position tolerance unless it sets one (ik)
      goal_angle: 0.008726646259971648  # rad, 0.5 deg: a goal's angle tolerance (ik)
    as_built_offsets:          # m, passive cables as built minus the reference (hedra-calibrate)
      saddle: 0.0
      rim: 0.0
      axial: 0.0

driver_node:
  ros__parameters:
    port: /dev/ttyACM0          # the Arduino Mega's USB serial (udev: see README); mock/sim
                                # boards replace it with their pty
    baud: 115200                # bit/s, the firmware's UART rate (driver, PROTOCOL.md)
    calibration_file: prototype_calibration.yaml  # drive train; a bare name is looked up in
                                # share/hedra_bringup/config by hedra-bringup and the launch file
    watchdog_ms: 250            # ms of host silence before the board stops (driver)
    cycle_rate: 100.0           # Hz, board request/reply cycles (driver)
    status_rate: 50.0           # Hz, /hedra/joint_states and /hedra/board_status (driver)
    diagnostics_rate: 1.0       # Hz, /diagnostics (driver)
    command_timeout: 0.5        # s, older commands are stale and never move a motor (driver)
    reply_timeout: 0.04         # s per attempt (driver; a 4-motor STATUS at 115200 is ~5 ms)
    retries: 2                  # extra attempts before the link counts as lost (driver)
    garbled_timeout: 1.0        # s of bytes without a valid frame before the link counts as lost (driver)
    reconnect_backoff_initial: 0.1  # s, first reconnect delay (driver)
    reconnect_backoff_max: 2.0  # s, longest reconnect delay, doubling (driver)
    settle_delay: 2.0           # s after opening: the Mega resets on DTR (driver)
    connect_timeout: 10.0       # s for the first handshake (bringup: loaded CI machine)
    autostart: false            # hedra-bringup / the launch file drive the lifecycle themselves
    autostart_timeout: 0.0      # s, autostart gives up after it (0: never; driver)
    kp: 0.01                    # duty/count, board position loop P gain (driver)
    ki: 0.0                     # duty/(count s), driver default: untuned on the robot
    kd: 0.0                     # duty s/count (driver)
    i_limit: 0.3                # duty, bound of the integral term (driver)

gripper_node:
  ros__parameters:
    geometry_file: ''           # gripper geometry; '' = share/hedra_gripper/config/gripper.yaml
    actuator_name: gripper      # the gripper's actuator in the calibration (motor 3)
    command_kind: rest_length   # ActuatorCommand kind: rest_length (m) or counts
    open_position: 0.10         # m, gripper cable rest length fully open (calibration: 0.10)
    position_per_pull: -1.0     # m of rest length per m of pull: winding in shortens it
    goal_tolerance: 0.002       # m of aperture (gripper)
    stall_velocity_threshold: 0.005  # m/s of aperture: slower may be a stall (gripper)
    stall_timeout: 0.25         # s the stall condition must hold (gripper)
    stall_effort_threshold: 2.0 # N above the empty-gripper tension that counts as a load
    stall_effort_fraction: 0.9  # fraction of max_effort that counts as a load (gripper)
    closing_lead: 0.0015        # m of aperture the command leads the measurement (gripper)
    hold_squeeze: 0.0015        # m of aperture commanded inside the stall point (gripper)
    hold_backoff_speed: 0.01    # m/s of aperture: the fastest the hold loop moves the command,
                                # either way (it moves at hold_gain x the tension's distance
                                # from the band's middle; gripper)
    hold_gain: 0.0003           # m/s of aperture per N outside the hold band (gripper)
    hold_release_fraction: 0.8  # fraction of max_effort below which it squeezes again
    effort_time_constant: 0.05  # s, low-pass of the tension while holding (gripper)
    goal_timeout: 10.0          # s before a goal neither reached nor stalled aborts
    default_max_effort: 15.0    # N of cable tension for a goal with max_effort 0 (gripper)
    effort_per_amp: 35.0        # N/A, = the calibration's gripper tension_per_amp
    free_current: 0.08          # A, = the calibration's gripper free_current
    current_limit_margin: 1.25  # current limit = free + margin * max_effort / effort_per_amp
    max_speed: 0.0              # m/s of pull, 0 = the calibration's max_cable_speed
    control_rate: 50.0          # Hz, behaviour loop (gripper)
    state_rate: 20.0            # Hz, /hedra/gripper/state (gripper)
    joint_state_timeout: 0.5    # s without joint states before the driver counts as gone
    board_status_timeout: 1.0   # s without board status before the driver counts as gone
    allow_stalling: true        # a stall on an object ends the goal SUCCEEDED, stalled true
    require_board_status: true  # the driver counts as gone without /hedra/board_status

estimate_node:
  ros__parameters:
    profile: prototype          # hedra_ik profile: forward statics of the encoders' rest lengths
    branch_residual: 0.0        # N, tension residual that, lasting, relocates the estimate
                                # on another branch; 0 = off (the tensions from the motor
                                # currents must match the model: the simulation, not hardware)
    branch_time: 3.0            # s the residual must last with the motors still (estimate)
    still_speed: 0.0005         # m/s, slower actuators stand still (a holding motor reads
                                # 0 or one encoder step per sample) (estimate)
    body_damping: [0.0]         # N s/m per free body (one value: all); 0 = no damping
                                # model of the lagging bodies: not measured on the
                                # robot (the simulation passes its own) (estimate)
    body_angular_damping: [0.0]  # N m s/rad per free body (one value: all) (estimate)
    cable_damping_ratio: 0.0    # damping model: cable stretch-rate damping (estimate)

motion_node:
  ros__parameters:
    profile: prototype          # hedra_ik profile of the planner (= ik_node's)
    calibration_file: prototype_calibration.yaml  # cable speeds and travel limits; a bare
                                # name is looked up like driver_node's
    stream_rate: 50.0           # Hz, CableCommands along the plan (motion)
    feedback_rate: 10.0         # Hz, MoveTo feedback (motion)
    settle_time: 0.3            # s within tolerance after the path before REACHED (motion)
    settle_timeout: 5.0         # s after the path without settling before TIMEOUT (motion)
    default_timeout: 60.0       # s, a goal's timeout when it gives 0 (motion)
    estimate_timeout: 1.0       # s without a pose estimate while moving before ABORTED (motion)
    state_timeout: 0.5          # s without joint states / board status: driver lost (motion)
    tension_tolerance: 0.0      # N, REACHED also needs measured tensions this close to the
                                # estimate's (at rest); 0 = not judged (the mock board measures
                                # none; hardware untested) (motion)
    settle_gain: 0.0            # 1/s, integral correction of the end's commands by the
                                # encoders' error while settling; 0 = none (motion)
    max_settle_correction: 0.002  # m, bound of that correction (motion)
    still_speed: 0.0005         # m/s, that correction integrates only while every
                                # actuator is slower (motion)
    max_path_deviation: 0.01    # m off the planned path before ABORTED (motion)
    default_speed_scale: 0.3    # of the cable speeds for a goal giving 0: at 1.0 the simulated
                                # prototype ends a 42 deg bend on another branch (motion)
    min_actuator_tension: 2.0   # N, least actuator tension on every waypoint (motion)
    max_cable_speed: 0.03       # m/s, used only without a calibration_file (motion)
