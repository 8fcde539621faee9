"""HEDRA inverse kinematics: robot model, pose to configuration, force-density QP."""
