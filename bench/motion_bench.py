#!/usr/bin/env python3
"""
Motion planner benchmark on the prototype: planned paths against one-step commands.

Goals: ``--goals`` (50) equilibria drawn at random (``--seed``) from the taut points of the
reach map (:mod:`hedra_ik.reach`: slow straight ramps of a0 a1 a2 from upright, every
actuator >= the profile's 2 N all along the ramp), sent in order, each from where the
previous one left the robot, as POSE goals with the default tolerances (1 mm, 0.5 deg).

- Planned: ``MotionPlanner.plan`` from the last plan's end (the start is the previous
  plan's final rest lengths; a refused goal leaves the robot where it was). Measured: plan
  time (wall, in process), the code, the predicted final error to the goal, the largest
  end-effector move between consecutive waypoints, the path's duration at 10 mm/s.
- Step (the baseline, today's behaviour): forward statics warm-started from the previous
  equilibrium with the goal's actuator rest lengths in one step. Counted "on another
  branch" when it settles more than 1 mm from the goal's equilibrium.

``--sim N``: the first N goals also go, in order, as MoveTo POSE goals to hedra-bringup's
graph on the simulated prototype (MuJoCo behind the serial protocol, over DDS), with
motion_node's ``tension_tolerance`` (0.5 N), ``settle_time`` (0.6 s), ``settle_gain``
(0.5 /s) and ``settle_timeout`` (20 s), estimate_node's ``branch_residual`` (1 N) and its
damping model with the simulation's damping (``hedra_sim.closed_loop.twin_damping``; REACHED
then waits for the modelled bodies too) as given: the result code (REACHED within the default
tolerances, 1 mm / 0.5 deg, judged by motion_node on the pose estimate and the tensions),
the time from sending to the result, the ground truth at the result (the first
``/hedra/sim/ee_pose`` stamped after it) against the goal, and its largest distance, while
moving, from the path the in-process planner predicts (tracking). A goal counts as
reached in the simulation when it is REACHED and that ground truth lies within 1 mm /
0.5 deg (and within 5 mm / 2 deg, the demo's tolerance). ``--sim-baseline`` first sends
the same goals to a fresh simulated robot with the profile's values (tensions not judged,
settle time 0.3 s, no settle correction, no branch check): REACHED on the pose estimate
alone. ``--diagnose`` prints every goal's row (message, estimate and ground-truth errors, rest
lengths); ``--sim-wait S`` measures the ground truth and the estimate again S s after each
result (before the next goal).

Results: docs/BENCHMARKS.md. Run ``flock /tmp/bench.lock python bench/motion_bench.py``
from the workspace root (``source scripts/env.sh``; for ``--sim`` also a ROS_DOMAIN_ID).
"""

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'hedra_ik'))

from hedra_ik import reach  # noqa: E402
from hedra_ik.forward_statics import ForwardStaticsError  # noqa: E402
from hedra_ik.ik_interface import solver_for  # noqa: E402
from hedra_ik.kinematics import quat_angle_between  # noqa: E402
from hedra_ik.motion import MotionGoal, MotionPlanner, MotionSettings, POSE  # noqa: E402

SPEED = 0.01  # m/s per actuator
BRANCH_TOL = 1e-3  # m: a step that settles farther than this from the goal left its branch


def draw_goals(uik, count, seed):
    """Return ``count`` taut reach-map points drawn at random and the map's size."""
    rows = reach.reach_map(uik, math.radians(15.0), (0.0, 0.005, 0.01), 0.06, 0.001)
    taut = [r for r in rows if r.path_taut]
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(taut), size=count, replace=len(taut) < count)
    return [taut[i] for i in picks], len(rows), len(taut)


def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _dist_mm(pose_msg, position):
    p = pose_msg.pose.position
    return float(np.linalg.norm(np.array([p.x, p.y, p.z]) - np.asarray(position))) * 1e3


def percentile(values, q):
    """Return the q-th percentile of a list (nan for an empty one)."""
    return float(np.percentile(values, q)) if values else float('nan')


def run(count, seed):
    """Run the benchmark; return a dict of results."""
    t0 = time.perf_counter()
    uik = solver_for('prototype').warm_up()
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    goals, map_points, map_taut = draw_goals(uik, count, seed)
    map_s = time.perf_counter() - t0
    names = uik.model.actuator_names
    planner = MotionPlanner(uik, MotionSettings.for_model(uik.model, {a: SPEED for a in names}))
    start = dict(zip(names, uik.reference_l0.tolist()))
    step_eq, step_l0 = uik.reference_eq, uik.reference_l0.copy()
    rows, paths = [], []
    from tqdm import tqdm  # progress on stderr, updated between goals: nothing inside the timing
    bar = tqdm(goals, desc='motion_bench plans', unit='goal', file=sys.stderr)
    for k, point in enumerate(bar):
        goal = MotionGoal(tuple(point.ee_position.tolist()), tuple(point.ee_quat.tolist()), POSE)
        cpu = time.thread_time()
        plan = planner.plan(start, goal)
        cpu = time.thread_time() - cpu
        row = {'goal': k + 1, 'code': plan.code, 'plan_ms': plan.plan_time_s * 1e3,
               'plan_cpu_ms': cpu * 1e3,
               'tilt_deg': math.degrees(point.tilt), 'message': plan.message[:160]}
        if plan.ok:
            row['final_error_mm'] = float(np.linalg.norm(plan.ee_positions[-1] -
                                                         point.ee_position)) * 1e3
            row['final_angle_deg'] = math.degrees(quat_angle_between(plan.ee_quats[-1],
                                                                     point.ee_quat))
            row['largest_ee_step_mm'] = plan.extra['largest_ee_step'] * 1e3
            row['duration_s'] = plan.duration
            row['waypoints'] = len(plan.times)
            row['min_tension_n'] = float(plan.actuator_tensions[1:].min())
            start = plan.sample(plan.duration)
        paths.append(plan.ee_positions.copy() if plan.ok else None)
        t1 = time.perf_counter()
        try:
            step_eq = uik.fs.solve_vectors(uik.passive_l0, point.actuator_rest_lengths, step_eq)
            step_l0 = point.actuator_rest_lengths.copy()
            row['step_error_mm'] = float(np.linalg.norm(step_eq.ee_position -
                                                        point.ee_position)) * 1e3
        except ForwardStaticsError as exc:
            row['step_error_mm'] = float('nan')
            row['step_failure'] = exc.code
        row['step_ms'] = (time.perf_counter() - t1) * 1e3
        rows.append(row)
        bar.set_postfix_str(f'{plan.code} {row["plan_ms"]:.0f} ms, step '
                            f'{row["step_error_mm"]:.2f} mm off')
    del step_l0
    ok = [r for r in rows if r['code'] == 'OK']
    plan_ms = [r['plan_ms'] for r in rows]
    ok_ms = [r['plan_ms'] for r in ok]
    step_ms = [r['step_ms'] for r in rows]
    off = [r for r in rows if not (r['step_error_mm'] <= BRANCH_TOL * 1e3)]
    plan_off = [r for r in ok if r['final_error_mm'] > BRANCH_TOL * 1e3]
    return {
        'date_utc': time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime()),
        'machine': {'nproc': os.cpu_count(), 'platform': platform.platform(),
                    'python': platform.python_version(), 'numpy': np.__version__,
                    'load_average': os.getloadavg()},
        'goals': count, 'seed': seed, 'setup_s': setup_s, 'reach_map_s': map_s,
        'reach_map_points': map_points, 'reach_map_taut': map_taut,
        'codes': {c: sum(r['code'] == c for r in rows) for c in sorted({r['code'] for r in rows})},
        'fraction_ok': len(ok) / count,
        'plan_ms_p50': percentile(plan_ms, 50), 'plan_ms_p99': percentile(plan_ms, 99),
        'plan_ms_max': max(plan_ms), 'ok_plan_ms_p50': percentile(ok_ms, 50),
        'plan_cpu_ms_p50': percentile([r['plan_cpu_ms'] for r in rows], 50),
        'plan_cpu_ms_p99': percentile([r['plan_cpu_ms'] for r in rows], 99),
        'ok_plan_ms_p99': percentile(ok_ms, 99),
        'step_ms_p50': percentile(step_ms, 50),
        'planned_final_error_mm_p50': percentile([r['final_error_mm'] for r in ok], 50),
        'planned_final_error_mm_max': max([r['final_error_mm'] for r in ok] or [float('nan')]),
        'planned_final_angle_deg_max': max([r['final_angle_deg'] for r in ok] or [float('nan')]),
        'planned_off_goal': len(plan_off),
        'largest_ee_step_mm_max': max([r['largest_ee_step_mm'] for r in ok] or [float('nan')]),
        'duration_s_p50': percentile([r['duration_s'] for r in ok], 50),
        'min_tension_n': min([r['min_tension_n'] for r in ok] or [float('nan')]),
        'step_on_another_branch': len(off),
        'step_error_mm_p50': percentile([r['step_error_mm'] for r in rows
                                         if math.isfinite(r['step_error_mm'])], 50),
        'step_error_mm_max': max([r['step_error_mm'] for r in rows
                                  if math.isfinite(r['step_error_mm'])] or [float('nan')]),
        'rows': rows, '_goals': goals, '_paths': paths,
    }


def run_sim(goals, paths, count, wait_after=0.0, diagnose=False, tension_tolerance=0.0,
            branch_residual=0.0, settle_time=0.3, settle_gain=0.0, settle_timeout=5.0,
            damping_model=False):
    """Send the first ``count`` goals as MoveTo to the simulated prototype; return rows."""
    import threading

    from geometry_msgs.msg import PoseStamped
    from hedra_bringup.graph import HedraGraph
    from hedra_ik.moveto import path_deviation
    from hedra_msgs.action import MoveTo
    from rclpy.action import ActionClient
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    class Client(Node):
        def __init__(self, context):
            super().__init__('motion_bench_client', context=context)
            self.move = ActionClient(self, MoveTo, '/hedra/move_to')
            self.truth, self.estimates, self.joints = [], [], []
            self.create_subscription(PoseStamped, '/hedra/sim/ee_pose',
                                     lambda m: self.truth.append((time.monotonic(), m)), 50)
            self.create_subscription(PoseStamped, '/hedra/ee_pose_estimate',
                                     lambda m: self.estimates.append((time.monotonic(), m)),
                                     50)
            self.create_subscription(JointState, '/hedra/joint_states',
                                     lambda m: self.joints.append((time.monotonic(), m)), 50)

    def wait(future, timeout):
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise TimeoutError(f'no answer within {timeout} s')
        return future.result()

    holder = {}

    def make_client(context):
        holder['c'] = Client(context)
        return holder['c']
    loaded = {'reply_timeout': 0.25, 'retries': 4, 'watchdog_ms': 2000}
    # motion_node likewise (test_moveto_sim's values): a 0.63 s gap in the joint states of
    # the shared machine ended a goal ABORTED "link lost" at the default 0.5 s
    loaded_motion = {'state_timeout': 2.0, 'estimate_timeout': 2.0}
    estimate = {'branch_residual': branch_residual}
    if damping_model:
        from hedra_sim.closed_loop import twin_damping
        estimate.update(twin_damping('prototype'))
    graph = HedraGraph('prototype', 'sim', enable=True, extra_nodes=[make_client],
                       overrides={'driver_node': loaded,
                                  'motion_node': {**loaded_motion,
                                                  'tension_tolerance': tension_tolerance,
                                                  'settle_time': settle_time,
                                                  'settle_gain': settle_gain,
                                                  'settle_timeout': settle_timeout},
                                  'estimate_node': estimate})
    graph.start()
    rows = []
    try:
        c = holder['c']
        if not c.move.wait_for_server(timeout_sec=60.0):
            raise RuntimeError('no MoveTo server')
        deadline = time.monotonic() + 60.0
        while not c.truth and time.monotonic() < deadline:
            time.sleep(0.05)
        codes = {v: k for k, v in vars(MoveTo.Result).items()
                 if k.isupper() and isinstance(v, int)}
        from tqdm import tqdm  # progress on stderr, updated between goals
        bar = tqdm(goals[:count], desc='motion_bench MoveTo', unit='goal', file=sys.stderr)
        for k, point in enumerate(bar):
            goal = MoveTo.Goal(mode=MoveTo.Goal.MODE_POSE)
            goal.target.header.frame_id = 'hedra_base'
            pos, q = goal.target.pose.position, goal.target.pose.orientation
            pos.x, pos.y, pos.z = (float(v) for v in point.ee_position)
            q.x, q.y, q.z, q.w = (float(v) for v in point.ee_quat)
            t0 = time.monotonic()
            handle = wait(c.move.send_goal_async(goal), 60.0)
            result = wait(handle.get_result_async(), 300.0).result
            elapsed = time.monotonic() - t0
            # the ground truth at the result: the first pose the simulation stamped after it
            done_at = c.get_clock().now().nanoseconds * 1e-9
            deadline = time.monotonic() + 10.0
            while not any(_stamp(m) >= done_at for _, m in list(c.truth)) and \
                    time.monotonic() < deadline:
                time.sleep(0.02)
            moving = [m for t, m in list(c.truth) if t >= t0 and _stamp(m) < done_at]
            at_result = [m for _, m in list(c.truth) if _stamp(m) >= done_at][:1]
            final = at_result[0].pose.position if at_result else None
            row = {'goal': k + 1, 'code': codes.get(result.code, str(result.code)),
                   'message': result.message[:300], 'time_s': elapsed,
                   'estimate_error_mm': result.position_error * 1e3}
            t_end = time.monotonic()
            time.sleep(wait_after)
            later = [m for t, m in list(c.truth) if t >= t_end]
            est = [m for t, m in list(c.estimates) if t >= t_end]
            if later:
                row['truth_error_later_mm'] = _dist_mm(later[-1], point.ee_position)
            if est:
                row['estimate_error_later_mm'] = _dist_mm(est[-1], point.ee_position)
            if est and later:
                q = later[-1].pose.position
                row['estimate_vs_truth_mm'] = _dist_mm(est[-1], (q.x, q.y, q.z))
            if c.joints:
                js = c.joints[-1][1]
                values = dict(zip(js.name, js.position))
                row['rest_lengths_mm'] = [values[a] * 1e3 for a in ('a0', 'a1', 'a2')]
                row['goal_rest_lengths_mm'] = (point.actuator_rest_lengths * 1e3).tolist()
            if final is not None:
                truth = np.array([final.x, final.y, final.z])
                row['truth_error_mm'] = float(np.linalg.norm(truth - point.ee_position)) * 1e3
                q = at_result[0].pose.orientation
                row['truth_angle_deg'] = math.degrees(quat_angle_between(
                    (q.x, q.y, q.z, q.w), point.ee_quat))
            if paths[k] is not None and moving:
                row['tracking_mm'] = max(path_deviation(paths[k], (m.pose.position.x,
                                                                   m.pose.position.y,
                                                                   m.pose.position.z))
                                         for m in moving) * 1e3
            rows.append(row)
            bar.set_postfix_str(f'{row["code"]} in {elapsed:.1f} s, truth '
                                f'{row.get("truth_error_mm", float("nan")):.2f} mm off')
            if diagnose:
                bar.write(f'goal {k + 1}: ' + json.dumps(
                    {k: v for k, v in row.items() if k != 'goal'}, default=float),
                    file=sys.stderr)
    finally:
        graph.stop()
    return rows


def main(argv=None):
    """Run and print the benchmark (``--json`` writes every row too)."""
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--goals', type=int, default=50)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--json', help='write the results (every goal) to this file')
    parser.add_argument('--sim-wait', type=float, default=0.0, metavar='S',
                        help='after each MoveTo result wait S s and measure the ground truth '
                        'and the estimate again')
    parser.add_argument('--diagnose', action='store_true',
                        help='print every MoveTo goal\'s row (result message, estimate, '
                        'ground truth, rest lengths)')
    parser.add_argument('--tension-tolerance', type=float, default=0.5, metavar='N',
                        help='motion_node tension_tolerance for the --sim goals (0: REACHED '
                        'judged on the pose estimate alone)')
    parser.add_argument('--settle-time', type=float, default=0.6, metavar='S',
                        help='motion_node settle_time for the --sim goals (the profile: 0.3)')
    parser.add_argument('--settle-gain', type=float, default=0.5, metavar='G',
                        help='motion_node settle_gain for the --sim goals, 1/s (the profile: 0)')
    parser.add_argument('--branch-residual', type=float, default=1.0, metavar='N',
                        help='estimate_node branch_residual for the --sim goals (0: off)')
    parser.add_argument('--settle-timeout', type=float, default=20.0, metavar='S',
                        help='motion_node settle_timeout for the --sim goals (the profile: 5)')
    parser.add_argument('--no-damping-model', action='store_true',
                        help='no estimate_node damping model for the --sim goals (default: '
                        'the simulation\'s damping, hedra_sim.closed_loop.twin_damping)')
    parser.add_argument('--sim-baseline', action='store_true',
                        help='first send the --sim goals with the profile\'s values '
                        '(tensions not judged, settle time 0.3 s, no settle correction, no '
                        'branch check) to a new '
                        'simulated robot, as the baseline')
    parser.add_argument('--sim', type=int, default=0, metavar='N',
                        help='also send the first N goals as MoveTo to the simulated prototype')
    args = parser.parse_args(argv)
    res = run(args.goals, args.seed)
    if args.sim:
        goals, paths = res.pop('_goals'), res.pop('_paths')
        if args.sim_baseline:
            res['sim_baseline'] = sim_summary(run_sim(goals, paths, args.sim, args.sim_wait,
                                                      args.diagnose))
        res['sim'] = sim_summary(run_sim(goals, paths, args.sim, args.sim_wait, args.diagnose,
                                         args.tension_tolerance, args.branch_residual,
                                         args.settle_time, args.settle_gain,
                                         args.settle_timeout, not args.no_damping_model))
        res['sim']['settle_time_s'] = args.settle_time
        res['sim']['settle_timeout_s'] = args.settle_timeout
        res['sim']['damping_model'] = not args.no_damping_model
        res['sim']['settle_gain'] = args.settle_gain
        res['sim']['tension_tolerance_n'] = args.tension_tolerance
        res['sim']['branch_residual_n'] = args.branch_residual
    res.pop('_goals', None)
    res.pop('_paths', None)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump(res, stream, indent=1, default=float)
    summary = {k: v for k, v in res.items() if k != 'rows'}
    for key in ('sim', 'sim_baseline'):
        if key in summary:
            summary[key] = {k: v for k, v in summary[key].items() if k != 'rows'}
    print(json.dumps(summary, indent=1, default=float))
    refused = [r for r in res['rows'] if r['code'] != 'OK']
    for r in refused:
        print(f'goal {r["goal"]}: {r["code"]} tilt {r["tilt_deg"]:.1f} deg: {r["message"]}')
    return 0


def sim_summary(sim):
    """Return the summary of :func:`run_sim`'s rows (the rows included)."""
    done = [r for r in sim if r['code'] == 'REACHED']

    def within(r, mm, deg):
        return r.get('truth_error_mm', math.inf) <= mm and \
            r.get('truth_angle_deg', math.inf) <= deg
    return {
        'reached_truth_within_goal_tolerance': sum(within(r, 1.0, 0.5) for r in done),
        'reached_truth_within_5mm_2deg': sum(within(r, 5.0, 2.0) for r in done),
        'fraction_reached_truth_within_5mm_2deg':
            sum(within(r, 5.0, 2.0) for r in done) / max(1, len(sim)),
        'goals': len(sim), 'codes': {c: sum(r['code'] == c for r in sim)
                                     for c in sorted({r['code'] for r in sim})},
        'fraction_reached': len(done) / max(1, len(sim)),
        'time_s_p50': percentile([r['time_s'] for r in done], 50),
        'time_s_max': max([r['time_s'] for r in done] or [float('nan')]),
        'truth_error_mm_p50': percentile([r['truth_error_mm'] for r in done
                                          if 'truth_error_mm' in r], 50),
        'truth_error_mm_max': max([r['truth_error_mm'] for r in done
                                   if 'truth_error_mm' in r] or [float('nan')]),
        'tracking_mm_p50': percentile([r['tracking_mm'] for r in done
                                       if 'tracking_mm' in r], 50),
        'tracking_mm_max': max([r['tracking_mm'] for r in done if 'tracking_mm' in r]
                               or [float('nan')]),
        'rows': sim}


if __name__ == '__main__':
    sys.exit(main())
