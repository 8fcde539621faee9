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
graph on the simulated prototype (MuJoCo behind the serial protocol, over DDS): the result
code (REACHED within the default tolerances), the time from sending to the result, the
ground truth's final error to the goal and its largest distance, while moving, from the
path the in-process planner predicts (tracking).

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


def run_sim(goals, paths, count):
    """Send the first ``count`` goals as MoveTo to the simulated prototype; return rows."""
    import threading

    from geometry_msgs.msg import PoseStamped
    from hedra_bringup.graph import HedraGraph
    from hedra_ik.moveto import path_deviation
    from hedra_msgs.action import MoveTo
    from rclpy.action import ActionClient
    from rclpy.node import Node

    class Client(Node):
        def __init__(self, context):
            super().__init__('motion_bench_client', context=context)
            self.move = ActionClient(self, MoveTo, '/hedra/move_to')
            self.truth = []
            self.create_subscription(PoseStamped, '/hedra/sim/ee_pose',
                                     lambda m: self.truth.append((time.monotonic(), m)), 50)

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
    graph = HedraGraph('prototype', 'sim', enable=True, extra_nodes=[make_client],
                       overrides={'driver_node': loaded})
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
            moving = [m for t, m in list(c.truth) if t >= t0]
            final = moving[-1].pose.position if moving else None
            row = {'goal': k + 1, 'code': codes.get(result.code, str(result.code)),
                   'message': result.message[:160], 'time_s': elapsed,
                   'estimate_error_mm': result.position_error * 1e3}
            if final is not None:
                truth = np.array([final.x, final.y, final.z])
                row['truth_error_mm'] = float(np.linalg.norm(truth - point.ee_position)) * 1e3
            if paths[k] is not None and moving:
                row['tracking_mm'] = max(path_deviation(paths[k], (m.pose.position.x,
                                                                   m.pose.position.y,
                                                                   m.pose.position.z))
                                         for m in moving) * 1e3
            rows.append(row)
            bar.set_postfix_str(f'{row["code"]} in {elapsed:.1f} s, truth '
                                f'{row.get("truth_error_mm", float("nan")):.2f} mm off')
    finally:
        graph.stop()
    return rows


def main(argv=None):
    """Run and print the benchmark (``--json`` writes every row too)."""
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--goals', type=int, default=50)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--json', help='write the results (every goal) to this file')
    parser.add_argument('--sim', type=int, default=0, metavar='N',
                        help='also send the first N goals as MoveTo to the simulated prototype')
    args = parser.parse_args(argv)
    res = run(args.goals, args.seed)
    if args.sim:
        sim = run_sim(res.pop('_goals'), res.pop('_paths'), args.sim)
        done = [r for r in sim if r['code'] == 'REACHED']
        res['sim'] = {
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
    res.pop('_goals', None)
    res.pop('_paths', None)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump(res, stream, indent=1, default=float)
    summary = {k: v for k, v in res.items() if k != 'rows'}
    if 'sim' in summary:
        summary['sim'] = {k: v for k, v in summary['sim'].items() if k != 'rows'}
    print(json.dumps(summary, indent=1, default=float))
    refused = [r for r in res['rows'] if r['code'] != 'OK']
    for r in refused:
        print(f'goal {r["goal"]}: {r["code"]} tilt {r["tilt_deg"]:.1f} deg: {r["message"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
