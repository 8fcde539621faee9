#!/usr/bin/env python3
"""
Grasp-and-release trials of the HEDRA gripper model (a benchmark, not a test).

Runs N trials per object (default 25: the paper's hardware trials were 19/25 for the soft
ball and 23/25 for the tensegrity toy) with a randomised object size and a randomised
placement error of the arm, entirely in simulation and without ROS:

    hedra_gripper.behaviour.GraspBehaviour (the state machine gripper_node runs, at 50 Hz,
    fed the encoder position and the current-derived tension one control period late)
      -> SET_TARGETS frames -> hedra_driver.board.BoardLogic (the mock board's logic,
         1 kHz position loop, current limit, faults) when importable, else a minimal
         position loop of the same shape
      -> hedra_gripper.plant.GripperPlant on motor 3 (motor, spool, spring, linkage,
         object).

A trial succeeds when all four stages pass (see SUCCESS below); the reason of the first
failing stage is counted.  The model has no slip dynamics, no finger bending, spherical
objects only and no cable stretch: its numbers say what the geometry, the spring and the
stall logic allow, not what the hardware achieves.

    python bench/gripper_bench.py                    # 25 trials per object, seed 1
    python bench/gripper_bench.py --trials 100 --sweep
"""

import argparse
import math
import random
import sys
import time

from hedra_gripper import behaviour as bh
from hedra_gripper.behaviour import BehaviourConfig, GraspBehaviour, Measurement
from hedra_gripper.kinematics import GripperModel, load_geometry
from hedra_gripper.plant import GRAVITY, GripperPlant, make_object

SUCCESS = """\
success = all of:
  1 approach: with the jaws fully open, every fingertip clears the object's horizontal
    extent by >= 2 mm, and the palm is above the object (centre height >= radius);
  2 grasp:    the Grasp goal (position 0, max_effort {max_effort:g} N) ends SUCCEEDED with
    stalled = true within 10 s, and no motor fault latches;
  3 hold:     after 1 s of holding, all three fingertips press on the object, its centre
    is below the fingertips (not squeezed out of the jaws), and the fingertip friction
    mu * sum(N_i), averaged over the last 0.5 s, carries 1.5 x its weight (a lift at 0.5 g);
  4 release:  the open goal ends SUCCEEDED with reached_goal, no fingertip touches the
    object any more, and the jaws are back to >= 43 mm."""

PAPER = {'ball': (19, 25, 'soft rubber ball, 24 g'),
         'toy': (23, 25, 'tensegrity toy, 97 g')}
SIZES = {'ball': (0.055, 0.065), 'toy': (0.045, 0.055)}  # m, uniform diameter ranges
CONTROL_DT = 0.02     # s, behaviour / command rate (50 Hz)
LOOP_HZ = 1000        # board loop
CLEARANCE = 0.002     # m, fingertip pad clearance on approach
CURRENT_MARGIN = 1.25  # limit = free + margin * max_effort / (N per A), as gripper_node


class Board:
    """Motor 3 of the driver's BoardLogic (or a minimal stand-in) over the plant."""

    def __init__(self, plant):
        """Wire the plant in as motor 3 of a 4-motor board."""
        self.plant = plant
        self.t = 0.0
        try:
            from hedra_driver import board, protocol
            from hedra_driver.plant import DCMotorPlant
        except ImportError:
            self.logic = None
            self.kind = 'minimal P loop (hedra_driver not importable)'
            self.target, self.setpoint, self.limit = 0.0, 0.0, 2.0
            self.position, self.current, self.faults = 0.0, 0.0, 0
            return
        self.p = protocol
        self.kind = 'hedra_driver.board.BoardLogic'
        self.logic = board.BoardLogic([DCMotorPlant() for _ in range(3)] + [plant],
                                      counts_per_rev=20, loop_hz=LOOP_HZ, now=0.0)
        self._send(protocol.Enable(protocol.mask_of([3])))

    def _send(self, msg):
        frame = self.p.Frame(msg.TYPE, 1, msg.pack())
        return self.p.decode(self.p.FrameParser().feed(self.logic.handle(frame, self.t))[0])

    def command(self, target_counts, max_current):
        """Send one SET_TARGETS for motor 3; return (position counts, current A, faults)."""
        if self.logic is None:
            self.target, self.limit = target_counts, max_current
            return self.position, self.current, self.faults
        ma = max(1, min(65535, int(max_current * 1000.0)))
        status = self._send(self.p.SetTargets((0, 0, 0, int(round(target_counts))),
                                              None, (0, 0, 0, ma)))
        if not isinstance(status, self.p.Status):
            raise RuntimeError(f'board refused SET_TARGETS: {status}')
        m = status.motors[3]
        return m.position, m.current_ma / 1000.0, m.faults

    def advance(self, dt):
        """Run the board for dt seconds."""
        if self.logic is not None:
            self.t += dt
            self.logic.advance(self.t, max_steps=100000)
            return
        h = 1.0 / LOOP_HZ
        for _ in range(int(round(dt / h))):
            self.setpoint += max(-3000 * h, min(3000 * h, self.target - self.setpoint))
            duty = max(-1.0, min(1.0, 0.01 * (self.setpoint - self.plant.position)))
            if self.current > self.limit:
                duty *= self.limit / self.current
            self.position, self.current = self.plant.step(h, duty)
            self.position = math.floor(self.position)


class Trial:
    """One grasp-and-release trial."""

    def __init__(self, geometry, model, name, diameter, offset, height, max_effort=15.0):
        """Place the object (diameter m, lateral offset m, centre height above the palm m)."""
        self.max_effort = max_effort
        self.model = model
        self.obj = make_object(name, diameter=diameter, offset=offset)
        self.height = height
        self.plant = GripperPlant(geometry, self.obj, model=model)
        self.board = Board(self.plant)
        cfg = BehaviourConfig(open_aperture=model.open_aperture,
                              closed_aperture=model.closed_aperture)
        self.behaviour = GraspBehaviour(cfg, lambda a: model.holding_tension(
            model.clamp_aperture(a), 0.0))
        self.per_amp = self.plant.tension_per_amp()
        self.t = 0.0
        self.reading = (0.0, 0.0, 0)   # counts, A, faults, one control period old
        self.grip_log = []

    def fingertip_height(self, aperture):
        """Height of a fingertip above the palm at an aperture, m."""
        pull = self.model.pull(self.model.clamp_aperture(aperture))
        return self.model.aperture_model.finger_length * math.cos(
            self.model.aperture_model.finger_angle(pull))

    def _measure(self):
        counts, amps, _ = self.reading
        pull = min(max(counts / self.plant.counts_per_metre, 0.0), self.model.max_pull)
        effort = max(0.0, amps - self.plant.free_current) * self.per_amp  # as the driver
        return Measurement(self.t, self.model.aperture(pull), effort)

    def run_goal(self, position, max_effort, seconds):
        """Run one Grasp goal; return its GraspResult (None on timeout)."""
        self.behaviour.start(self.t, position, max_effort)
        return self.hold(seconds, max_effort, stop_on_result=True)

    def hold(self, seconds, max_effort, stop_on_result=False):
        """Step the loop for ``seconds``; return the goal's result when one comes."""
        end = self.t + seconds
        while self.t < end:
            out = self.behaviour.update(self._measure())
            target = self.model.pull(self.model.clamp_aperture(out.command)) \
                if math.isfinite(out.command) else None
            if target is not None:
                limit = self.plant.free_current + CURRENT_MARGIN * max_effort / self.per_amp
                self.reading = self.board.command(target * self.plant.counts_per_metre, limit)
            self.board.advance(CONTROL_DT)
            self.t += CONTROL_DT
            self.grip_log.append((self.t, list(self.plant.contact_forces)))
            if stop_on_result and out.result is not None:
                return out.result
        return None

    def run(self):
        """Return (success, reason)."""
        model, obj = self.model, self.obj
        cx, cy = obj.offset
        for k in range(model.n_fingers):
            a = 2.0 * math.pi * k / model.n_fingers
            if cx * math.cos(a) + cy * math.sin(a) + obj.radius > \
                    model.open_aperture - CLEARANCE:
                return False, 'approach: a fingertip lands on the object'
        if self.height < obj.radius:
            return False, 'approach: the palm hits the object'
        result = self.run_goal(0.0, self.max_effort, 10.0)
        if result is None or result.outcome != bh.SUCCEEDED or not result.stalled:
            why = result.message if result else 'timeout'
            return False, f'grasp: no stall on the object ({why})'
        if self.reading[2]:
            return False, f'grasp: motor fault 0x{self.reading[2]:02x}'
        self.grip_log.clear()
        self.hold(1.0, self.max_effort)
        if self.reading[2]:
            return False, f'hold: motor fault 0x{self.reading[2]:02x}'
        if min(self.plant.contact_forces) <= 0.0:
            return False, 'hold: not all fingertips on the object'
        if self.height > self.fingertip_height(self.plant.aperture):
            return False, 'hold: squeezed out (centre above the fingertips)'
        recent = [sum(f) for t, f in self.grip_log if t >= self.t - 0.5]
        grip = sum(recent) / len(recent)
        if obj.friction * grip < 1.5 * obj.mass * GRAVITY:
            return False, 'hold: friction cannot carry 1.5 x the weight'
        result = self.run_goal(1.0, self.max_effort, 10.0)
        if result is None or not result.reached_goal:
            return False, 'release: the jaws did not reopen'
        if max(self.plant.contact_forces) > 0.0 or self.plant.aperture < 0.043:
            return False, 'release: the object is still touched'
        return True, ''


def run_object(geometry, model, name, trials, sigma_xy, sigma_z, rng, max_effort=15.0,
               bar=None):
    """Run the trials of one object; return (successes, reasons, board kind)."""
    successes, reasons, kind = 0, {}, ''
    for _ in range(trials):
        diameter = rng.uniform(*SIZES[name])
        offset = (rng.gauss(0.0, sigma_xy), rng.gauss(0.0, sigma_xy))
        radius = 0.5 * diameter
        # The arm aims the centre midway between the palm (height R) and the fingertips.
        trial = Trial(geometry, model, name, diameter, offset, 0.0, max_effort)
        aim = 0.5 * (radius + trial.fingertip_height(radius))
        trial.height = aim + rng.gauss(0.0, sigma_z)
        ok, why = trial.run()
        kind = trial.board.kind
        successes += ok
        if not ok:
            reasons[why] = reasons.get(why, 0) + 1
        if bar is not None:
            bar.update(1)
    return successes, reasons, kind


def main(argv=None):
    """Run the benchmark and print a Markdown report."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--trials', type=int, default=25)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--sigma-xy', type=float, default=0.005,
                    help='m, std of the lateral placement error per axis')
    ap.add_argument('--sigma-z', type=float, default=0.005,
                    help='m, std of the vertical placement error')
    ap.add_argument('--max-effort', type=float, default=15.0,
                    help='N, the Grasp goals\' max_effort (cable tension limit)')
    ap.add_argument('--sweep', action='store_true',
                    help='also run placement errors of 0, 2.5, 5, 10 and 15 mm')
    args = ap.parse_args(argv)
    geometry = load_geometry()
    model = GripperModel(geometry)
    started = time.monotonic()
    from tqdm import tqdm  # progress on stderr, one step per trial; the report is stdout
    sigmas = (0.0, 0.0025, 0.005, 0.010, 0.015) if args.sweep else ()
    bar = tqdm(total=2 * args.trials * (1 + len(sigmas)), desc='gripper_bench', unit='trial',
               file=sys.stderr)
    print(f'gripper_bench: {args.trials} trials per object, seed {args.seed}, placement '
          f'sigma {args.sigma_xy * 1e3:.1f} mm lateral (per axis), '
          f'{args.sigma_z * 1e3:.1f} mm vertical\n')
    print(SUCCESS.format(max_effort=args.max_effort) + '\n')
    print('| object | diameter | model successes | paper (hardware) | failures |')
    print('|---|---|---|---|---|')
    kind = ''
    for name in ('ball', 'toy'):
        rng = random.Random(f'{args.seed}-{name}')
        ok, reasons, kind = run_object(geometry, model, name, args.trials, args.sigma_xy,
                                       args.sigma_z, rng, args.max_effort, bar)
        lo, hi = SIZES[name]
        paper = PAPER[name]
        why = '; '.join(f'{n} x {r}' for r, n in sorted(reasons.items())) or '-'
        print(f'| {name} ({paper[2]}) | {lo * 1e3:.0f}-{hi * 1e3:.0f} mm | '
              f'{ok}/{args.trials} | {paper[0]}/{paper[1]} | {why} |')
    if sigmas:
        print('\nplacement error sweep (same seed; sigma lateral per axis = vertical):\n')
        print('| sigma | ball | toy |')
        print('|---|---|---|')
        for sigma in sigmas:
            row = []
            for name in ('ball', 'toy'):
                rng = random.Random(f'{args.seed}-{name}')
                ok, _, _ = run_object(geometry, model, name, args.trials, sigma, sigma, rng,
                                      args.max_effort, bar)
                row.append(f'{ok}/{args.trials}')
            print(f'| {sigma * 1e3:.1f} mm | {row[0]} | {row[1]} |')
    bar.close()
    print(f'\nboard: {kind}; {time.monotonic() - started:.1f} s wall')
    return 0


if __name__ == '__main__':
    sys.exit(main())
