"""HEDRA three-jaw gripper: linkage kinematics, grasp behaviour, Grasp action node."""
