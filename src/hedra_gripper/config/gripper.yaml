# HEDRA three-jaw gripper geometry. SI units throughout: m, N, N/m, rad, kg, s, A, V.
# "paper" = a number from the HEDRA paper; "assumed" = a number this package chose because
# the paper gives none (see hedra_gripper/README.md for the geometry). Calibrate on hardware.
schema: hedra.gripper_geometry/1
name: paper
mass: 0.280              # kg, whole gripper (paper); carried by the arm as payload
fingers: 3               # fingers at 120 deg about the gripper axis
linkage:                 # one offset slider-crank per finger
  finger_length: 0.07245     # m, L1 (paper): finger pivot O -> fingertip T
  coupler_length: 0.023      # m, L2 (paper): slider pin S -> finger lever pin B
  ground_link: 0.054         # m (paper): palm triangle side = pivot-to-pivot distance
  lever_length: 0.032        # m, |OB| (assumed; makes the tips meet on the axis at full pull)
  lever_angle: -1.4444       # rad, angle of OB from the finger's direction (assumed)
  slider_pin_radius: 0.003   # m, radius of the slider pins S from the axis (assumed)
  open_finger_angle: 0.19197 # rad (11 deg) from the axis, fully open (assumed): 45 mm aperture
spring:
  free_length: 0.035     # m (paper)
  closed_length: 0.015   # m, length when fully closed (paper) -> 20 mm of cable pull
  open_length: 0.035     # m, length when fully open (assumed = free: no preload)
  rate: 400.0            # N/m (assumed): 8 N of spring force fully closed
# Optional measured table that replaces the linkage model (pull from 0, apertures falling):
# calibration_table: {pull: [0.0, 0.01, 0.02], aperture: [0.045, 0.024, 0.0]}
calibration_table: null
drive:                   # motor + spool winding the gripper cable (used by the mock plant)
  spool_radius: 0.005        # m (assumed)
  counts_per_rev: 3120       # encoder counts per output revolution: 20 CPR x 156:1 (spec)
  supply_voltage: 12.0       # V (assumed 12 V Pololu 20D)
  winding_resistance: 10.9   # ohm (assumed: ~1.1 A stall at 12 V)
  back_emf_constant: 1.76    # V s/rad at the output shaft (assumed: ~65 rpm no load)
  gear_efficiency: 0.09943   # (assumed) -> 35 N of tension per A, hedra_driver's calibration
  time_constant: 0.01        # s, first-order speed response (assumed)
  free_current: 0.08         # A drawn whenever the bridge drives (hedra_driver's calibration)
