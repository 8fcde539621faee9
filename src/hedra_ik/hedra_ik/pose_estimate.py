"""
Pose estimate from the encoders: actuator rest lengths -> where the robot has settled.

The driver publishes every actuator's clustered rest length (m) as the ``position`` of
``/hedra/joint_states``. With the passive cables at their as-built rest lengths, the
forward-statics equilibrium for those rest lengths, warm-started from the previous estimate
(so it follows the branch the robot is on), gives every body's pose and the end-effector
pose. No rclpy here; :mod:`hedra_ik.estimate_node` is the ROS wrapper.
"""

from dataclasses import dataclass
import time

import numpy as np

from hedra_ik.forward_statics import ForwardStaticsError
from hedra_ik.solver import IKResult
from hedra_ik.underactuated import UnderactuatedIK


@dataclass
class Estimate:
    """One pose estimate (``ok`` False: no stable equilibrium, see ``code``/``message``)."""

    ok: bool
    code: str
    message: str
    actuator_rest_lengths: np.ndarray
    solve_time: float
    result: IKResult = None  # body poses, tensions (for markers and documents)
    equilibrium: object = None  # the ForwardStaticsResult

    @property
    def ee_position(self):
        """Return the estimated end-effector position (3,) in ``hedra_base``."""
        return self.equilibrium.ee_position

    @property
    def ee_quat(self):
        """Return the estimated end-effector orientation ``[x, y, z, w]``."""
        return self.equilibrium.ee_quat


class PoseEstimator:
    """Warm-started forward statics of one robot, fed actuator rest lengths."""

    def __init__(self, profile='prototype', overrides=None, **fs_options):
        """
        Build the model (as-built passive lengths from its reference solution).

        :param profile: an :class:`UnderactuatedIK`, an :class:`hedra_ik.solver.IKSolver`,
            or a profile name/dict
        :param fs_options: options of :class:`hedra_ik.forward_statics.ForwardStatics`
        """
        if isinstance(profile, UnderactuatedIK):
            self.uik = profile
        else:
            self.uik = UnderactuatedIK(profile, overrides, **fs_options)
        self.model = self.uik.model
        self.last = None
        self._last_l0 = None

    def rest_lengths_from_joint_state(self, names, positions):
        """
        Return the actuator rest lengths (model order) from JointState names and positions.

        :raises ValueError: when an actuator is missing or a value is not finite
        """
        values = dict(zip(names, positions))
        missing = [a for a in self.model.actuator_names if a not in values]
        if missing:
            raise ValueError(f'joint state lacks actuator(s) {", ".join(missing)}')
        out = np.array([float(values[a]) for a in self.model.actuator_names])
        if not np.all(np.isfinite(out)):
            raise ValueError(f'joint state has a non-finite rest length: {out.tolist()}')
        return out

    def reset(self):
        """Forget the warm start (the next estimate starts from the reference pose)."""
        self.last = None
        self._last_l0 = None

    def estimate(self, actuator_rest_lengths):
        """
        Estimate body and end-effector poses for actuator rest lengths (m, model order).

        Warm-started from the last estimate moved to first order by the rest-length change
        (:meth:`ForwardStatics.predict`), then from the last estimate itself, then from the
        reference configuration. A failure keeps the last good estimate as the warm start.
        """
        start_time = time.perf_counter()
        l0 = np.asarray(actuator_rest_lengths, dtype=float).reshape(-1)
        starts = [self.uik.ik.reference.config]
        if self.last is not None:
            starts.insert(0, self.last)
            if self._last_l0 is not None and np.all(np.isfinite(l0)) and \
                    l0.shape == self._last_l0.shape:
                starts.insert(0, self.uik.fs.predict(self.last, self._last_l0, l0))
        error = None
        for start in starts:
            try:
                eq = self.uik.fs.solve_vectors(self.uik.passive_l0, l0, start)
            except ForwardStaticsError as exc:
                error = exc
                continue
            self.last, self._last_l0 = eq, l0.copy()
            config = self.uik.equilibrium_configuration(eq)
            statics = self.uik.equilibrium_statics(eq, l0, config)
            result = IKResult('OK', '', eq.ee_position.tolist(), eq.ee_quat.tolist(),
                              self.model, config=config, statics=statics)
            result.residual = statics.residual
            result.solve_time = time.perf_counter() - start_time
            return Estimate(True, 'OK', '', l0, result.solve_time, result, eq)
        return Estimate(False, error.code, str(error), l0, time.perf_counter() - start_time)
