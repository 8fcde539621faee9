"""HEDRA physics simulation: MuJoCo model from the profile, simulated board."""
