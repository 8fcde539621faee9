"""
The grasp behaviour closing the loop over hedra_driver's board logic and the gripper plant.

Skipped without hedra_driver.  The loop is bench/gripper_bench.py's: the behaviour at
50 Hz fed the encoder position and the current-derived tension one period late, SET_TARGETS
to motor 3 of ``BoardLogic`` (1 kHz position loop, current limit, fault latches) with the
current limit gripper_node sends (free current + 1.25 x max_effort).
"""

import math

from hedra_gripper import behaviour as bh
from hedra_gripper.behaviour import BehaviourConfig, GraspBehaviour, Measurement
from hedra_gripper.plant import GripperPlant, make_object
import pytest

CONTROL_DT = 0.02
CURRENT_MARGIN = 1.25


class Loop:
    """Behaviour -> board logic -> plant, as the benchmark wires them."""

    def __init__(self, obj):
        board = pytest.importorskip('hedra_driver.board')
        self.p = pytest.importorskip('hedra_driver.protocol')
        from hedra_driver.plant import DCMotorPlant

        self.plant = GripperPlant(obj=obj)
        self.model = model = self.plant.model
        self.logic = board.BoardLogic([DCMotorPlant() for _ in range(3)] + [self.plant],
                                      counts_per_rev=20, loop_hz=1000, now=0.0)
        self.t = 0.0
        self.reading = (0.0, 0.0, 0)  # counts, A, faults: one control period old
        self.peak_tension = 0.0
        self._send(self.p.Enable(self.p.mask_of([3])))
        cfg = BehaviourConfig(open_aperture=model.open_aperture,
                              closed_aperture=model.closed_aperture)
        self.behaviour = GraspBehaviour(cfg, lambda a: model.holding_tension(
            model.clamp_aperture(a), 0.0))

    def _send(self, msg):
        frame = self.p.Frame(msg.TYPE, 1, msg.pack())
        return self.p.decode(self.p.FrameParser().feed(self.logic.handle(frame, self.t))[0])

    def _measure(self):
        counts, amps, _ = self.reading
        pull = min(max(counts / self.plant.counts_per_metre, 0.0), self.model.max_pull)
        effort = max(0.0, amps - self.plant.free_current) * self.plant.tension_per_amp()
        return Measurement(self.t, self.model.aperture(pull), effort)

    def grasp(self, max_effort, seconds=10.0):
        """Run a closing goal to 0 with ``max_effort``; return its result (None: timeout)."""
        self.behaviour.start(self.t, 0.0, max_effort)
        amps = self.plant.free_current + CURRENT_MARGIN * max_effort \
            / self.plant.tension_per_amp()
        while self.t < seconds:
            out = self.behaviour.update(self._measure())
            if math.isfinite(out.command):
                counts = self.model.pull(self.model.clamp_aperture(out.command)) \
                    * self.plant.counts_per_metre
                status = self._send(self.p.SetTargets(
                    (0, 0, 0, int(round(counts))), None, (0, 0, 0, int(amps * 1000.0))))
                m = status.motors[3]
                self.reading = (m.position, m.current_ma / 1000.0, m.faults)
            for _ in range(int(round(CONTROL_DT * 1000))):
                self.t += 0.001
                self.logic.advance(self.t, max_steps=10)
                self.peak_tension = max(self.peak_tension, self.plant.tension)
            if out.result is not None:
                return out.result
        return None


# Ball grasps of `gripper_bench.py --max-effort 4 --sigma-xy 0.01 --sigma-z 0.01` (seed 1,
# trials 2, 7, 10, 19) that latched OVERCURRENT: the closing command kept its speed lead
# (up to another closing_lead) into the contact, the soft ball turned it into ~9.4 N of
# tension (the current limit is 5 N), the board's limiter cut the duty to ~0 and the loaded
# jaws back-drove the motor with a current above the limit for the 100 ms that latch it.
@pytest.mark.parametrize('diameter, offset', [
    (0.0607598, (0.0034909, 0.0154687)),
    (0.0583324, (0.0112342, 0.0026955)),
    (0.0639303, (0.0085991, -0.0070535)),
    (0.0560350, (-0.0086055, 0.0098427)),
])
def test_low_max_effort_grasp_on_soft_ball_latches_no_fault(diameter, offset):
    loop = Loop(make_object('ball', diameter=diameter, offset=offset))
    result = loop.grasp(4.0)
    assert result is not None and result.outcome == bh.SUCCEEDED and result.stalled
    motor = loop.logic.motors[3]
    assert motor.faults == 0 and motor.enabled
    assert loop.peak_tension < 8.0  # was 9.2 ... 9.5 N with the speed lead in the contact
