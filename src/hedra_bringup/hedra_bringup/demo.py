"""
``hedra-demo`` (``make demo``): the paper's actuation modes on the simulated prototype.

Starts the whole graph in this process (:class:`hedra_bringup.graph.HedraGraph`: ik_node,
driver_node, gripper_node, estimate_node, motion_node) on the MuJoCo robot of hedra_sim
behind the serial protocol (``hedra-sim-board``, a ball between the gripper's jaws),
enables the motors and, as a planner would, sends every arm goal as a MoveTo action
(``/hedra/move_to``: planned along the robot's equilibrium branch, ramped within the cable
speeds, judged arrived on the pose estimate) and grasp goals on ``/hedra/gripper/grasp``.
Each phase is then judged on the simulation's ground truth (``/hedra/sim/ee_pose``): within
5 mm and 2 degrees of the goal (the angle between the end-effector z axes on the prototype,
whose twist follows the three cables; the full rotation on paper_sim), held for ``hold`` s.
The grasp must end stalled on the ball with the jaws at most 8 mm into its 30 mm radius,
the release must reach its open goal with the jaws clear of the ball.

Robot profile ``prototype`` (default): the physical HEDRA, three motors winding the clustered
cables a0 a1 a2, every other cable passive.  Its goals are poses the robot can hold: the
forward-statics equilibrium of rest lengths changed from the upright reference (computed
here, along the robot's branch from upright), sent in mode POSITION_TILT, each mode from the
upright pose (a MoveTo home first, judged too):

- ``bend_one``: winding one cable, a0 in by 15 mm (a1, a2 paid out 7.5 mm to stay taut);
- ``bend_two``: winding two, a0 and a1 in by 20 mm (a2 in by 6 mm, or it goes slack);
- ``contract``: all three in by 10 mm, an axial contraction;
- ``large_bend`` and ``home``: a0 in by 27 mm (a1, a2 out 13.5 mm), a bend of about 42
  degrees, and back to upright;
- ``grasp`` and ``release``: the gripper closes on the simulated 60 mm rubber ball
  (hedra_gripper's plant: motor, spool, linkage, spring, ball; not part of the MuJoCo
  model) until it stalls on it, then opens.

Robot profile ``paper_sim`` (``--profile paper_sim``): the paper's NTRT model, every one of
its 45 cables an actuator; shape goals in mode POSE: a bend toward one base vertex, between
two, an axial contraction, an axial twist, bends around the circle, the grasp and release.
Either robot runs on the bringup config of its name (``config/<profile>.yaml``).

Output: one line per phase (goal, achieved pose, error, MoveTo's outcome and time, the
actuators wound in most, max tension) and, in ``out/``, a PNG of every phase's
configuration (bars red, cables blue, darker = more tension; node positions and cable
tensions of the simulation), the end-effector trajectory against the goals, actuator rest
lengths and tensions (from current) over time, ``run.mcap`` (every message published under
/hedra, markers included, and /diagnostics: a rosbag2-compatible MCAP recording,
``--record``), tidy tables derived from it (``joint_states.csv``, ``cable_commands.csv``,
``board_status.csv``, ``poses.csv``, ``topics.csv``: one row per observation) and
``phases.csv``.  Exit 0 when every phase meets its tolerance, 1 when one does not, 2 when
the graph cannot start.
"""

import argparse
import csv
import math
import os
import sys
import threading
import time

from hedra_common.text import help_text
from hedra_ik.kinematics import matrix_to_quat, quat_to_matrix, rotation_angle
from hedra_ik.kinematics import shape_configuration
from hedra_ik.moveto import OUTCOMES
from hedra_ik.solver import IKSolver
from hedra_msgs.action import Grasp, MoveTo
import numpy as np
from rclpy.action import ActionClient
from rclpy.node import Node

from hedra_bringup import plots
from hedra_bringup.config import ConfigError
from hedra_bringup.recorder import Recorder

TOL_M = 5e-3
TOL_RAD = math.radians(2.0)
BALL_RADIUS = 0.030  # m, hedra_gripper's 'ball' preset (60 mm)
# The driver's reply timeout 0.25 s with 4 retries (default 0.04 s, 2) and the board's
# watchdog 2 s (250 ms): the demo shares a 2-core machine with the simulation, and a starved
# process must not read as a lost link (seen: 667 ms without a reply at a load average of 13).
LOADED_MACHINE = {'reply_timeout': 0.25, 'retries': 4, 'watchdog_ms': 2000}
# motion_node's silence bounds likewise (0.5 s without joint states, 1 s without an estimate
# in the bringup configs): a MoveTo home aborted on 0.53 s without joint states on that machine.
LOADED_MACHINE_MOTION = {'state_timeout': 2.0, 'estimate_timeout': 2.0}


HOME = (0.0, 0.0, 0.0)
PROTOTYPE_PHASES = [  # every actuation mode from the upright pose, as the paper shows them
    ('bend_one', 'bend by one cable (a0)', 'pose', [HOME, (-0.015, 0.0075, 0.0075)]),
    ('bend_two', 'bend by two cables (a0 a1)', 'pose', [HOME, (-0.02, -0.02, -0.006)]),
    ('contract', 'contraction by all three', 'pose', [HOME, (-0.01, -0.01, -0.01)]),
    ('large_bend', 'large bend (a0)', 'pose', [HOME, (-0.027, 0.0135, 0.0135)]),
    ('home', 'back home (upright)', 'pose', [HOME]),
    ('grasp', 'grasp the ball', 'grasp', []),
    ('release', 'release the ball', 'release', []),
]


def phases(short=False, profile='prototype'):
    """
    Return the phases: ``(name, label, kind, goals)``.

    ``goals`` of pose phases: prototype, actuator rest-length changes from the reference
    (a0, a1, a2; m); paper_sim, shapes ``(bend deg, direction deg, twist deg, contraction)``.
    """
    if profile == 'prototype':
        return list(PROTOTYPE_PHASES)
    circle = [(30.0, d, 0.0, 0.0) for d in ((0, 90, 180, 270) if short else
                                            (0, 45, 90, 135, 180, 225, 270, 315))]
    return [
        ('bend_one', 'bend by one cable', 'pose', [(40.0, 90.0, 0.0, 0.0)]),
        ('bend_two', 'bend by two cables', 'pose', [(40.0, 30.0, 0.0, 0.0)]),
        ('contract', 'contraction by all three', 'pose', [(0.0, 0.0, 0.0, 0.2)]),
        ('twist', 'axial twist', 'pose', [(0.0, 0.0, 25.0, 0.0)]),
        ('circle', 'bends around the circle', 'pose', circle),
        ('grasp', 'grasp the ball', 'grasp', []),
        ('release', 'release the ball', 'release', []),
    ]


def plan_names(short=False, profile='prototype'):
    """Return the names of the phases, in order."""
    return [p[0] for p in phases(short, profile)]


def goal_poses(profile, short=False):
    """
    Return ``{goal: (position, quaternion, MoveTo mode)}`` of every pose phase's goals.

    Computed before the graph runs (forward statics is seconds of CPU in this process).
    """
    out = {}
    if profile == 'prototype':
        from hedra_ik.pose_estimate import PoseEstimator
        estimator = PoseEstimator('prototype')
        for _, _, kind, goals in phases(short, profile):
            for change in goals:
                estimator.reset()  # along the branch from upright, as the robot is assembled
                est = estimator.estimate(estimator.uik.reference_l0 + np.asarray(change))
                if not est.ok:
                    raise RuntimeError(f'no equilibrium for the change {change}: '
                                       f'{est.message}')
                out[change] = (np.array(est.ee_position), np.array(est.ee_quat),
                               MoveTo.Goal.MODE_POSITION_TILT)
        return out
    model = IKSolver(profile).model
    for _, _, kind, goals in phases(short, profile):
        for bend, direction, twist, contraction in goals:
            config = shape_configuration(model, math.radians(bend), math.radians(direction),
                                         math.radians(twist), contraction)
            out[(bend, direction, twist, contraction)] = (
                config.ee_position, matrix_to_quat(config.ee_rotation), MoveTo.Goal.MODE_POSE)
    return out


class Planner(Node):
    """The demo's planner: MoveTo goals for the arm, Grasp goals for the gripper."""

    def __init__(self, context):
        """Create the MoveTo and Grasp action clients."""
        super().__init__('hedra_demo_planner', context=context)
        self.move = ActionClient(self, MoveTo, '/hedra/move_to')
        self.grasp = ActionClient(self, Grasp, '/hedra/gripper/grasp')

    def move_goal(self, position, quat, mode):
        """Return a MoveTo goal in hedra_base with the server's default tolerances."""
        goal = MoveTo.Goal(mode=mode)
        goal.target.header.frame_id = 'hedra_base'
        goal.target.header.stamp = self.get_clock().now().to_msg()
        p, q = goal.target.pose.position, goal.target.pose.orientation
        p.x, p.y, p.z = (float(v) for v in position)
        q.x, q.y, q.z, q.w = (float(v) for v in quat)
        return goal

    def destroy_node(self):
        """Destroy the action clients, then the node."""
        self.move.destroy()
        self.grasp.destroy()
        super().destroy_node()


def _wait_future(future, timeout):
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    done.wait(timeout)
    return future.result() if future.done() else None


def _pose_of(msg):
    p, q = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z]), quat_to_matrix([q.x, q.y, q.z, q.w])


class Demo:
    """Runs the phases against a started graph and collects what the plots need."""

    def __init__(self, graph, recorder, planner, out_dir, short=False, poses=None,
                 reference=None, model=None):
        """
        Keep the graph's parts; nothing runs before :meth:`run`.

        :param poses: :func:`goal_poses` of the profile
        :param reference: ``{actuator: rest length m}`` of the upright reference
        :param model: the profile's :class:`hedra_ik.model.RobotModel`
        """
        self.graph, self.rec, self.planner = graph, recorder, planner
        self.out = out_dir
        self.short = short
        self.bag_path = None  # the run's MCAP recording, set once it is closed
        self.hold = 0.6 if short else 1.0
        self.settle_timeout = 30.0  # s after MoveTo's result for the ground truth to hold
        self.profile = graph.profile_name
        self.poses = poses
        self.model = model
        self.reference = reference
        self.goals = []    # (t0, t1, position)
        self.marks = []    # (t, label)
        self.results = []  # dicts, one per phase
        self.pictures = []  # captured configurations, drawn by render()

    # ------------------------------------------------------------------ helpers

    def wait_for_ground_truth(self, timeout=60.0):
        """Wait until the simulation's pose, the joint states and the MoveTo server are up."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.rec.last('/hedra/sim/ee_pose') and self.rec.last('/hedra/joint_states') \
                    and self.rec.last('/hedra/ee_pose_estimate') \
                    and self.planner.move.server_is_ready():
                return True
            time.sleep(0.05)
        return False

    def measured_tensions(self):
        """Return ``{actuator: tension N}`` from the newest joint states."""
        last = self.rec.last('/hedra/joint_states')
        return dict(zip(last[1].name, last[1].effort)) if last else {}

    def truth_error(self, position, quat, mode):
        """Return (m, rad) of the newest ground truth to a goal (the angle as ``mode`` asks)."""
        pos, rot = _pose_of(self.rec.last('/hedra/sim/ee_pose')[1])
        goal_rot = quat_to_matrix(quat)
        if mode == MoveTo.Goal.MODE_POSE:
            angle = rotation_angle(rot.T @ goal_rot)
        else:
            angle = math.acos(max(-1.0, min(1.0, float(rot[:, 2] @ goal_rot[:, 2]))))
        return float(np.linalg.norm(pos - position)), angle

    def go_to(self, position, quat, mode):
        """
        Send one MoveTo goal, then watch the ground truth until it holds the goal.

        :return: (ok, error m, rad, seconds, MoveTo outcome, its message)
        """
        t0 = time.monotonic()
        outcome, message = 'no answer', ''
        handle = _wait_future(self.planner.move.send_goal_async(
            self.planner.move_goal(position, quat, mode)), 20.0)
        if handle is not None and handle.accepted:
            wrapped = _wait_future(handle.get_result_async(), 180.0)
            if wrapped is not None:
                code = wrapped.result.code
                outcome = OUTCOMES[code] if code < len(OUTCOMES) else str(code)
                message = wrapped.result.message
        err, within_since = (math.inf, math.inf), None
        deadline = time.monotonic() + (self.settle_timeout if outcome == 'REACHED' else 0.0)
        while True:  # the simulated bodies settle after the encoders (and the estimate)
            now = time.monotonic()
            err = self.truth_error(position, quat, mode)
            if err[0] <= TOL_M and err[1] <= TOL_RAD:
                within_since = within_since or now
                if now - within_since >= self.hold:
                    return True, err[0], err[1], now - t0, outcome, message
            else:
                within_since = None
            if now >= deadline:
                return False, err[0], err[1], now - t0, outcome, message
            ok, reason = self.graph.healthy()
            if not ok:
                raise RuntimeError(reason)
            time.sleep(0.02)

    def wound_in_most(self, count=3):
        """Return the ``count`` actuators the newest CableCommand shortens most (m)."""
        last = self.rec.last('/hedra/cable_command')
        if last is None:
            return []
        cmd = last[1]
        change = sorted((l0 - self.reference[n], n)
                        for n, l0 in zip(cmd.actuator_names, cmd.actuator_rest_lengths)
                        if n in self.reference)
        return [(n, d) for d, n in change[:count]]

    # ------------------------------------------------------------------ phases

    def pose_phase(self, name, label, shapes):
        """Run a phase of one or more MoveTo goals; return its result dict."""
        t_phase = self.rec.now()
        self.marks.append((t_phase, name))
        start = time.monotonic()
        worst = (0.0, 0.0)
        ok_all, sub = True, []
        outcomes = []
        for shape in shapes:
            position, quat, mode = self.poses[shape]
            t0 = self.rec.now()
            ok, err_m, err_rad, took, outcome, message = self.go_to(position, quat, mode)
            outcomes.append(outcome if not message else f'{outcome}: {message}')
            self.goals.append((t0, self.rec.now(), position))
            worst = (max(worst[0], err_m), max(worst[1], err_rad))
            ok_all &= ok
            achieved = _pose_of(self.rec.last('/hedra/sim/ee_pose')[1])[0]
            sub.append((shape, position, achieved, err_m, err_rad, took, ok))
        last = self.rec.last('/hedra/cable_command')
        plan_tensions = list(last[1].actuator_tensions) if last else []
        tensions = self.measured_tensions()
        result = {
            'phase': name, 'label': label, 'ok': ok_all, 'goal': sub[-1][1],
            'achieved': sub[-1][2], 'error_m': worst[0], 'error_rad': worst[1],
            'max_tension': max((v for k, v in tensions.items() if k != 'gripper'),
                               default=math.nan),
            'ik_max_tension': max(plan_tensions) if plan_tensions else math.nan,
            'time_s': time.monotonic() - start, 'shapes': sub, 'outcomes': outcomes,
            'wound_in': self.wound_in_most(), 'kind': 'pose',
        }
        self.capture(name, label, result, t_phase)
        return result

    def grasp_phase(self, name, label, position, max_effort, expect):
        """Send one Grasp goal; judge it by ``expect`` ('stalled' or 'reached')."""
        t_phase = self.rec.now()
        self.marks.append((t_phase, name))
        start = time.monotonic()
        result_msg, message = None, ''
        if not self.planner.grasp.wait_for_server(timeout_sec=10.0):
            message = 'no /hedra/gripper/grasp action server'
        else:
            handle = _wait_future(self.planner.grasp.send_goal_async(
                Grasp.Goal(position=position, max_effort=max_effort)), 10.0)
            if handle is None or not handle.accepted:
                message = 'grasp goal rejected'
            else:
                wrapped = _wait_future(handle.get_result_async(), 20.0)
                result_msg = wrapped.result if wrapped is not None else None
                message = result_msg.message if result_msg is not None else 'no result'
        if result_msg is None:
            ok, aperture, effort = False, math.nan, math.nan
        else:
            aperture, effort = result_msg.position, result_msg.effort
            if expect == 'stalled':  # on the ball: stalled, jaws at (into) its surface
                ok = result_msg.stalled and BALL_RADIUS - 8e-3 < aperture < BALL_RADIUS
            else:  # released: the gripper reached its open goal, the jaws clear the ball
                ok = result_msg.reached_goal and aperture > BALL_RADIUS + 5e-3
        last = self.rec.last('/hedra/sim/ee_pose')
        result = {
            'phase': name, 'label': label, 'ok': ok, 'aperture': aperture, 'effort': effort,
            'goal_aperture': position, 'stalled': bool(result_msg and result_msg.stalled),
            'reached': bool(result_msg and result_msg.reached_goal), 'message': message,
            'time_s': time.monotonic() - start, 'kind': 'grasp', 'max_effort': max_effort,
            'achieved': _pose_of(last[1])[0] if last else None,
            'max_tension': max((v for k, v in self.measured_tensions().items()
                                if k != 'gripper'), default=math.nan),
        }
        self.capture(name, label, result, t_phase, aperture=aperture, ball=expect == 'stalled')
        return result

    # ------------------------------------------------------------------ output

    def ground_truth(self):
        """Return (nodes (4N, 3), {tendon: tension N}) from the simulated board, or None."""
        board = self.graph.board
        board.send('nodes')
        nodes = board.wait_line('NODES ', 5.0)
        board.send('tensions')
        tensions = board.wait_line('TENSIONS ', 5.0)
        if nodes is None or tensions is None:
            return None
        xyz = np.array([float(v) for v in nodes.split()[1:]]).reshape(-1, 3)
        values = dict(item.split('=') for item in tensions.split()[1:])
        return xyz, {k: float(v) for k, v in values.items()}

    def capture(self, name, label, result, t_phase, aperture=None, ball=False):
        """Keep the simulation's configuration at the end of a phase (drawn later)."""
        truth = self.ground_truth()
        if truth is None:
            print(f'hedra-demo: no ground truth from the board for {name}', file=sys.stderr)
            return
        nodes, tendon = truth
        values = [tendon.get(n, math.nan) for n in self.model.cable_names]
        result['sim_max_tension'] = max((v for v in values if math.isfinite(v)),
                                        default=math.nan)
        gripper = None
        last = self.rec.last('/hedra/sim/ee_pose')
        if aperture is not None and last is not None and math.isfinite(aperture):
            pos, rot = _pose_of(last[1])
            gripper = {'ee': pos, 'axis': rot[:, 2], 'aperture': aperture,
                       'object_radius': BALL_RADIUS if ball else 0.0}
        if result['kind'] == 'pose':
            text = (f'{label}: error {result["error_m"] * 1e3:.1f} mm, '
                    f'{math.degrees(result["error_rad"]):.2f} deg')
        else:
            text = f'{label}: aperture {aperture * 1e3:.1f} mm'
        trail = [_pose_of(m)[0] for _, m in self.rec.since('/hedra/sim/ee_pose', t_phase)]
        index = len(self.results) + 1
        self.pictures.append((os.path.join(self.out, f'phase_{index}_{name}.png'), nodes,
                              values, f'HEDRA {self.profile}, simulation ground truth\n'
                              f'{text}',
                              gripper, result.get('goal'), trail))

    def render(self):
        """Draw the captured configurations (after the run: rendering is CPU-heavy)."""
        limits = plots.common_limits([p[1] for p in self.pictures]) if self.pictures else None
        for path, nodes, values, title, gripper, goal, trail in self.pictures:
            plots.configuration_png(path, nodes, self.model.cable_nodes, values, title,
                                    gripper=gripper, goal=goal, trail=trail, limits=limits)
        return [p[0] for p in self.pictures]

    def line(self, index, total, r):
        """Return the progress line of one phase."""
        head = f'[{index}/{total}] {r["label"]:<26}'
        if r['kind'] == 'pose':
            g, a = r['goal'] * 1e3, r['achieved'] * 1e3
            wound = ', '.join(f'{n} {d * 1e3:+.1f}' for n, d in r['wound_in'])
            goals = f'{len(r["shapes"])} goals, last ' if len(r['shapes']) > 1 else ''
            if self.profile == 'prototype' and len(r['shapes']) > 1:
                goals = 'home, then '
            return (f'{head} {goals}goal ({g[0]:6.1f} {g[1]:6.1f} {g[2]:6.1f}) mm  achieved '
                    f'({a[0]:6.1f} {a[1]:6.1f} {a[2]:6.1f}) mm  error {r["error_m"] * 1e3:.2f} mm '
                    f'{math.degrees(r["error_rad"]):.2f} deg  max tension '
                    f'{r.get("sim_max_tension", math.nan):.0f} N (plan {r["ik_max_tension"]:.0f} '
                    f'N, from current {r["max_tension"]:.0f} N)  MoveTo '
                    f'{"; ".join(r["outcomes"])}  {r["time_s"]:.1f} s  '
                    f'{"OK" if r["ok"] else "MISSED"}  [wound in most: {wound} mm]')
        effort = f'{r["max_effort"]:.0f} N' if r['max_effort'] else 'default'
        return (f'{head} goal aperture {r["goal_aperture"] * 1e3:.1f} mm, max effort '
                f'{effort}  achieved {r["aperture"] * 1e3:.1f} mm  stalled '
                f'{r["stalled"]}  reached {r["reached"]}  gripper tension {r["effort"]:.1f} N  '
                f'arm max tension {r.get("sim_max_tension", math.nan):.0f} N  '
                f'{r["time_s"]:.1f} s  '
                f'{"OK" if r["ok"] else "MISSED"}'
                + (f'  ({r["message"]})' if r['message'] else ''))

    def write_outputs(self):
        """Write the plots, the tables of the recording and phases.csv; return the paths."""
        paths = self.render()
        poses = self.rec.since('/hedra/sim/ee_pose')
        if poses:
            path = os.path.join(self.out, 'ee_trajectory.png')
            plots.trajectory_png(path, [t for t, _ in poses],
                                 [_pose_of(m)[0] for _, m in poses], self.goals, self.marks)
            paths.append(path)
        joints = self.rec.since('/hedra/joint_states')
        if joints:
            names = list(joints[-1][1].name)
            rows = [(t, m) for t, m in joints if list(m.name) == names]
            kinds = None if self.profile == 'prototype' else [
                'gripper' if n == 'gripper' else ('saddle' if '_s' in n else 'rim')
                for n in names]
            path = os.path.join(self.out, 'cables.png')
            plots.cables_png(path, [t for t, _ in rows], names,
                             [list(m.position) for _, m in rows],
                             [list(m.effort) for _, m in rows], kinds, self.marks)
            paths.append(path)
        if self.bag_path and os.path.isfile(self.bag_path):
            from hedra_bringup.bag import write_tables
            paths.append(self.bag_path)
            paths += write_tables(self.bag_path, self.out)
        path = os.path.join(self.out, 'phases.csv')
        with open(path, 'w', newline='', encoding='utf-8') as stream:
            writer = csv.writer(stream)
            writer.writerow(['phase', 'ok', 'error_mm', 'error_deg', 'aperture_mm',
                             'max_tension_sim_N', 'max_tension_from_current_N', 'time_s'])
            for r in self.results:
                writer.writerow([r['phase'], r['ok'],
                                 f'{r.get("error_m", math.nan) * 1e3:.3f}',
                                 f'{math.degrees(r.get("error_rad", math.nan)):.3f}',
                                 f'{r.get("aperture", math.nan) * 1e3:.2f}',
                                 f'{r.get("sim_max_tension", math.nan):.1f}',
                                 f'{r["max_tension"]:.1f}', f'{r["time_s"]:.2f}'])
        paths.append(path)
        return paths

    # ------------------------------------------------------------------ run

    def run(self):
        """Run every phase; print one line each; return True when all met the tolerance."""
        from tqdm import tqdm
        plan = phases(self.short, self.profile)
        total = len(plan)
        bar = tqdm(total=total, desc='hedra-demo', unit='phase', file=sys.stderr,
                   bar_format='{desc}: {n}/{total} phases |{bar}| {elapsed}{postfix}')
        for index, (name, label, kind, shapes) in enumerate(plan, 1):
            bar.set_postfix_str(label)
            if kind == 'pose':
                r = self.pose_phase(name, label, shapes)
            elif kind == 'grasp':
                r = self.grasp_phase(name, label, 0.0, 0.0, 'stalled')
            else:
                r = self.grasp_phase(name, label, 0.045, 0.0, 'reached')
            self.results.append(r)
            line = self.line(index, total, r)
            status = self.rec.last('/hedra/board_status')
            if not r['ok'] and status is not None:
                line += f'  (driver {status[1].driver_state} {status[1].fault_reason[:80]})'
            bar.write(line, file=sys.stdout)
            if kind == 'pose' and len(shapes) > 1 and self.profile != 'prototype':
                for shape, goal, achieved, err_m, err_rad, took, ok in r['shapes']:
                    bar.write(f'      bend {shape[0]:.0f} deg toward {shape[1]:5.1f} deg: '
                              f'error {err_m * 1e3:.2f} mm {math.degrees(err_rad):.2f} deg  '
                              f'{took:.1f} s  {"OK" if ok else "MISSED"}', file=sys.stdout)
            sys.stdout.flush()
            bar.update(1)
        bar.close()
        return all(r['ok'] for r in self.results)


def build_parser():
    """Return the command line of ``hedra-demo``."""
    ap = argparse.ArgumentParser(prog='hedra-demo', description=help_text(__doc__))
    ap.add_argument('--out', default='out', help='output directory (default: out)')
    ap.add_argument('--record', default=None, metavar='FILE',
                    help='rosbag2-compatible MCAP recording of the run (default: '
                         'OUT/run.mcap); the CSV tables are derived from it')
    ap.add_argument('--short', action='store_true',
                    help='shorter run for CI: shorter holds (paper_sim: 4 circle goals)')
    ap.add_argument('--profile', default='prototype', choices=('prototype', 'paper_sim'),
                    help='the robot: prototype (default), the three-motor robot; paper_sim, '
                         'the paper\'s simulation model, every cable actuated (each runs '
                         'on the bringup config of the same name)')
    return ap


def main(argv=None):
    """Run the demo; return 0 when every phase met its tolerance."""
    args = build_parser().parse_args(argv)
    if os.environ.get('HEDRA_DEMO_SHORT', '') not in ('', '0'):
        args.short = True
    os.makedirs(args.out, exist_ok=True)
    from hedra_bringup.graph import GraphError, HedraGraph
    wall = time.monotonic()
    holder = {}

    def recorder(context):
        holder['rec'] = Recorder(context)
        return holder['rec']

    def planner(context):
        holder['planner'] = Planner(context)
        return holder['planner']

    try:
        poses = goal_poses(args.profile, args.short)
        reference_ik = IKSolver(args.profile)
    except (RuntimeError, ValueError) as exc:
        print(f'hedra-demo: could not compute the goals: {exc}', file=sys.stderr)
        return 2
    bag_path = args.record or os.path.join(args.out, 'run.mcap')
    what = ('the three-motor prototype' if args.profile == 'prototype' else
            'the paper\'s simulation model, every cable actuated')
    print(f'hedra-demo: starting the graph on the simulated robot (profile {args.profile}: '
          f'{what}; MuJoCo behind the serial protocol) ...', flush=True)
    try:
        graph = HedraGraph(args.profile, 'sim', enable=True, board_args=['--object', 'ball'],
                           log_dir=args.out, threads=6, extra_nodes=[recorder, planner],
                           overrides={'driver_node': LOADED_MACHINE,
                                      'motion_node': LOADED_MACHINE_MOTION})
        from hedra_bringup.recording import RecordingThread
        holder['bag'] = RecordingThread(bag_path)
        graph.start()
    except (ConfigError, GraphError, RuntimeError, OSError) as exc:
        if 'bag' in holder:
            holder['bag'].close()
        print(f'hedra-demo: could not start the graph: {exc}', file=sys.stderr)
        return 2
    ok = False
    demo = Demo(graph, holder['rec'], holder['planner'], args.out, args.short, poses,
                reference_ik.reference.actuator_rest_lengths, reference_ik.model)
    try:
        if not demo.wait_for_ground_truth():
            print('hedra-demo: no ground truth from the simulation', file=sys.stderr)
            return 1
        print(f'hedra-demo: graph up in {time.monotonic() - wall:.1f} s; tolerance '
              f'{TOL_M * 1e3:.0f} mm and {math.degrees(TOL_RAD):.0f} deg on the simulation\'s '
              'end-effector pose', flush=True)
        try:
            ok = demo.run()
        except RuntimeError as exc:
            print(f'hedra-demo: stopped: {exc}', file=sys.stderr)
    finally:
        graph.stop()
        if 'bag' in holder:
            holder['bag'].close()
    demo.bag_path = bag_path if 'bag' in holder else None
    paths = demo.write_outputs()
    names = ', '.join(os.path.basename(p) for p in paths)
    print(f'hedra-demo: wrote {names} to {args.out}/', flush=True)
    total = len(plan_names(args.short, args.profile))
    print(f'hedra-demo: {sum(r["ok"] for r in demo.results)}/{total} '
          f'phases within tolerance; wall time {time.monotonic() - wall:.1f} s', flush=True)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
