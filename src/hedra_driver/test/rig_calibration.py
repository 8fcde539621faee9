"""The calibration of the test rigs and the driver benches: three cables and a gripper."""

CALIBRATION = {
    'schema': 'hedra.calibration/1',
    'actuators': {
        name: {'motor': i, 'pulley_radius': 0.006, 'rest_length_at_zero': 0.30,
               'min_rest_length': 0.29, 'max_rest_length': 0.31, 'max_cable_speed': 0.03,
               'tension_per_amp': 29.0, 'free_current': 0.05, 'max_current': 1.5}
        for i, name in enumerate(['a0', 'a1', 'a2'])
    },
}
CALIBRATION['actuators']['gripper'] = {
    'motor': 3, 'command': 'actuator', 'pulley_radius': 0.005, 'rest_length_at_zero': 0.10,
    'min_rest_length': 0.08, 'max_rest_length': 0.10, 'max_cable_speed': 0.02,
    'max_current': 1.0}
