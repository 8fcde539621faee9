#!/usr/bin/env python3
"""
hedra_ik forward statics benchmark: equilibrium solves, underactuated IK, pose estimate rate.

    python bench/forward_statics_bench.py [--samples 200] [--goals 60] [--ros]

Everything for N = 6 on the ``prototype`` profile (passive cables as built), in one run:

- forward statics: ``ForwardStatics.solve_vectors`` (Newton, exact Hessian) along a smooth
  trajectory of actuator rest lengths, warm-started from the previous equilibrium (what the
  estimator does) and cold from the reference pose; baseline ``scipy.optimize.minimize``
  (BFGS) on the same energy and the same analytic gradient (rotation vectors about the
  start, gradient mapped through the left Jacobian of SO(3)), gtol = the force tolerance;
- underactuated IK: ``UnderactuatedIK.solve_position`` on goals that are equilibria of a
  smooth actuator trajectory (reachable by construction), solved in order; cold random
  goals (position and pose mode; the reach atlas built once before, its time reported);
  pose goals turned 2 deg about the end-effector axis (an independent twist: UNREACHABLE,
  the whole search runs); baseline ``scipy.optimize.least_squares`` (method ``lm``,
  finite-difference Jacobian) on the same position residual with the same warm-started
  forward statics, from the reference rest lengths;
- pose estimate: ``PoseEstimator.estimate`` per 100 Hz joint state of that trajectory
  (in-process: per-call latency against the 10 ms period) and cold (no history: followed
  from the upright pose); with ``--ros``, also estimate_node over rclpy: JointState
  published at 100 Hz for 5 s, PoseStamped counted.

``--workspace`` prints only the quasi-static reach table instead.
"""

import argparse
import math
import os
import platform
import sys
import time

import numpy as np
from scipy.optimize import least_squares, minimize

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'hedra_ik'))

from hedra_ik import kinematics  # noqa: E402
from hedra_ik.forward_statics import exp_so3, skew  # noqa: E402
from hedra_ik.pose_estimate import PoseEstimator  # noqa: E402
from hedra_ik.underactuated import UnderactuatedIK  # noqa: E402


def left_jacobian(w):
    """Return J_l(w) of SO(3): exp(w + dw) = exp(J_l dw) exp(w) to first order."""
    theta = float(np.linalg.norm(w))
    k = skew(w)
    if theta < 1e-8:
        return np.eye(3) + 0.5 * k
    return (np.eye(3) + (1.0 - math.cos(theta)) / theta ** 2 * k
            + (theta - math.sin(theta)) / theta ** 3 * (k @ k))


def scipy_forward_statics(fs, l0, act, start_rot, start_pos):
    """Minimise the same energy with BFGS over (p, w) with R = exp(w) R_start."""
    n = fs.n

    def unpack(x):
        s = x.reshape(n - 1, 6)
        rot = start_rot.copy()
        pos = start_pos.copy()
        pos[1:] = s[:, :3]
        rot[1:] = exp_so3(s[:, 3:]) @ start_rot[1:]
        return rot, pos, s

    def fun(x):
        rot, pos, s = unpack(x)
        ev = fs.evaluate(rot, pos, l0, act, hessian=False)
        g = ev.gradient.reshape(n - 1, 6).copy()
        for k in range(n - 1):
            g[k, 3:] = left_jacobian(s[k, 3:]).T @ g[k, 3:]
        return ev.energy, g.reshape(-1)

    x0 = np.concatenate([start_pos[1:], np.zeros((n - 1, 3))], axis=1).reshape(-1)
    res = minimize(fun, x0, jac=True, method='BFGS',
                   options={'gtol': fs.force_tol, 'maxiter': 5000})
    rot, pos, _ = unpack(res.x)
    ev = fs.evaluate(rot, pos, l0, act, hessian=False)
    return rot, pos, float(np.abs(ev.gradient).max()), res.nit


def trajectory(uik, count, amplitude=0.006):
    """Smooth actuator rest lengths: a circle of bends plus a slow common shortening."""
    ref = uik.reference_l0
    t = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
    phase = np.array([0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0])
    common = -0.003 * (1.0 - np.cos(t))[:, None]
    return ref + amplitude * np.sin(t[:, None] + phase) + common


def stats(values):
    arr = np.asarray(values) * 1e3
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99)), float(arr.max())


def bench_forward(uik, lengths, rows):
    fs = uik.fs
    warm_t, cold_t, scipy_t, errors, scipy_res, scipy_err = [], [], [], [], [], []
    ref = uik.ik.reference.config
    last = ref
    warm_cpu, cold_cpu = [], []
    for i, act in enumerate(lengths):
        t0, c0 = time.perf_counter(), time.thread_time()
        eq = fs.solve_vectors(uik.passive_l0, act, last)
        warm_t.append(time.perf_counter() - t0)
        warm_cpu.append(time.thread_time() - c0)
        last = eq
        if i % 10:
            continue
        t0, c0 = time.perf_counter(), time.thread_time()
        cold = fs.solve_vectors(uik.passive_l0, act, ref)
        cold_t.append(time.perf_counter() - t0)
        cold_cpu.append(time.thread_time() - c0)
        errors.append(float(np.abs(cold.positions - eq.positions).max()))
        t0 = time.perf_counter()
        _, pos, res, _ = scipy_forward_statics(fs, uik.passive_l0, act, ref.rotations,
                                               ref.positions)
        scipy_t.append(time.perf_counter() - t0)
        scipy_res.append(res)
        scipy_err.append(float(np.abs(pos - eq.positions).max()))
    cpu = '; CPU time of the thread p50 {:.3f} / p99 {:.3f} ms (the rest of the wall time ' \
        'is waiting for a core)'
    rows.append(('forward statics, warm start (previous equilibrium)', len(warm_t),
                 *stats(warm_t), cpu.format(*stats(warm_cpu)[:2]).lstrip('; ')))
    rows.append(('forward statics, cold start (reference pose)', len(cold_t),
                 *stats(cold_t), f'same poses as warm within {max(errors):.1e} m'
                 + cpu.format(*stats(cold_cpu)[:2])))
    rows.append(('scipy BFGS, same energy+gradient, from reference', len(scipy_t),
                 *stats(scipy_t), f'residual <= {max(scipy_res):.1e} N, poses within '
                 f'{max(scipy_err):.1e} m of Newton'))
    return stats(warm_t)[0], stats(cold_t)[0], stats(scipy_t)[0]


def bench_ik(uik, lengths, rows):
    goals, eq = [], uik.ik.reference.config
    for act in lengths:
        eq = uik.fs.solve_vectors(uik.passive_l0, act, eq)
        goals.append(eq.ee_position.copy())
    times, errs, codes = [], [], {}
    uik.forget()
    for goal in goals:
        t0 = time.perf_counter()
        result = uik.solve_position(goal)
        times.append(time.perf_counter() - t0)
        codes[result.code] = codes.get(result.code, 0) + 1
        errs.append(result.position_error)
    rows.append(('underactuated IK (implicit Jacobian), goals in order', len(times),
                 *stats(times), f'codes {codes}, max error {max(errs):.1e} m'))
    # cold goals anywhere in +-15 mm of rest length (tilts to ~25 deg), atlas built first
    t0 = time.perf_counter()
    atlas = uik.atlas()
    atlas_time = time.perf_counter() - t0
    rng = np.random.default_rng(7)
    cold, snapped = [], 0
    while len(cold) < 20:
        delta = rng.uniform(-0.015, 0.015, 3)
        eq = uik.reference_eq
        jump = 0.0
        for s in np.linspace(0.0, 1.0, 16)[1:]:
            new = uik.fs.solve_vectors(uik.passive_l0, uik.reference_l0 + s * delta, eq)
            jump = max(jump, float(np.linalg.norm(new.ee_position - eq.ee_position)))
            eq = new
        if jump > 0.005:  # the ramp snapped (fell to another branch): not quasi-static
            snapped += 1
            continue
        cold.append(eq)
    for mode in ('position', 'pose'):
        c_times, c_codes, c_errs = [], {}, []
        for eq in cold:
            uik.forget()
            t0 = time.perf_counter()
            if mode == 'position':
                result = uik.solve_position(eq.ee_position)
            else:
                result = uik.solve_pose(eq.ee_position, eq.ee_quat)
            c_times.append(time.perf_counter() - t0)
            c_codes[result.code] = c_codes.get(result.code, 0) + 1
            c_errs.append((result.position_error, result.orientation_error))
        err = max(e[0] for e in c_errs)
        note = f'codes {c_codes}, max position error {err:.1e} m'
        if mode == 'pose':
            note += f', orientation {max(e[1] for e in c_errs):.1e} rad'
        else:
            note += (f'; atlas ({len(atlas)} entries) built once before: '
                     f'{atlas_time * 1e3:.0f} ms; {snapped} drawn goals skipped (their ramp '
                     'snapped > 5 mm in a 1/15 step)')
        rows.append((f'underactuated IK, cold random goals, {mode} mode (dL0 within '
                     '+-15 mm)', len(c_times), *stats(c_times), note))
    t_times, t_codes = [], {}
    for eq in cold[:10]:
        turn = kinematics.axis_angle_matrix([0.0, 0.0, 1.0], math.radians(2.0))
        turned = eq.ee_rotation @ turn
        uik.forget()
        t0 = time.perf_counter()
        result = uik.solve_pose(eq.ee_position, kinematics.matrix_to_quat(turned))
        t_times.append(time.perf_counter() - t0)
        t_codes[result.code] = t_codes.get(result.code, 0) + 1
    rows.append(('underactuated IK, the cold pose goals turned 2 deg about the ee axis',
                 len(t_times), *stats(t_times), f'codes {t_codes} (independent twist)'))
    # baseline: least_squares with finite differences on the same residual
    b_times, b_errs = [], []
    subset = goals[::max(1, len(goals) // 15)]
    for goal in subset:
        start = {'eq': uik.reference_eq}
        t0 = time.perf_counter()
        x0 = uik.reference_l0.copy()

        def residual(x, goal=goal, start=start):
            e = uik.fs.solve_vectors(uik.passive_l0, x, start['eq'])
            start['eq'] = e
            return e.ee_position - goal

        out = least_squares(residual, x0, method='lm', xtol=1e-15, ftol=1e-15, gtol=1e-15,
                            max_nfev=400)
        b_times.append(time.perf_counter() - t0)
        b_errs.append(float(np.linalg.norm(out.fun)))
    rows.append(('scipy least_squares (lm, finite differences), same residual, from the '
                 'reference', len(b_times), *stats(b_times), f'max error {max(b_errs):.1e} m'))
    uik.forget()
    cold_ik = []
    for goal in subset:
        uik.forget()
        t0 = time.perf_counter()
        uik.solve_position(goal)
        cold_ik.append(time.perf_counter() - t0)
    rows.append(('underactuated IK, the same goals cold (no last solution)', len(cold_ik),
                 *stats(cold_ik), ''))
    return stats(times)[0], stats(b_times)[0], stats(cold_ik)[0]


def bench_estimate(uik, lengths, rows):
    est = PoseEstimator(uik)
    est.reset()
    times = []
    for act in lengths:
        t0 = time.perf_counter()
        out = est.estimate(act)
        times.append(time.perf_counter() - t0)
        assert out.ok, out.message
    over = sum(t > 0.010 for t in times)
    rows.append(('pose estimate per joint state (in-process)', len(times), *stats(times),
                 f'{over} over the 10 ms period of 100 Hz'))
    cold = []
    for act in lengths[::10]:
        est.reset()
        t0 = time.perf_counter()
        assert est.estimate(act).ok
        cold.append(time.perf_counter() - t0)
    rows.append(('pose estimate, cold (followed from upright in <= 2 mm steps)', len(cold),
                 *stats(cold), ''))
    return times


def bench_ros(lengths, seconds=5.0):
    """Publish JointState at 100 Hz to estimate_node; count the PoseStamped received."""
    import threading
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from hedra_ik.estimate_node import EstimateNode
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get('ROS_DOMAIN_ID', 45)))
    node = EstimateNode(context=context)
    peer = rclpy.create_node('estimate_bench_peer', context=context)
    got = []
    pub = peer.create_publisher(JointState, '/hedra/joint_states', 10)
    peer.create_subscription(PoseStamped, '/hedra/ee_pose_estimate',
                             lambda m: got.append(time.perf_counter()), 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(peer)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    names = list(node.estimator.model.actuator_names)

    def publish(i):
        msg = JointState()
        msg.name = names
        msg.position = [float(v) for v in lengths[i % len(lengths)]]
        pub.publish(msg)

    end = time.monotonic() + 3.0
    while not got and time.monotonic() < end:  # discovery
        publish(0)
        time.sleep(0.02)
    time.sleep(0.1)
    got.clear()
    sent = 0
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        publish(sent)
        sent += 1
        time.sleep(max(0.0, start + sent * 0.01 - time.monotonic()))
    time.sleep(0.2)
    executor.shutdown()
    spinner.join(timeout=2.0)
    peer.destroy_node()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return sent, len(got), len(got) / seconds


def workspace(uik, directions=12, step=0.0005, longest=0.1, snap=0.005):
    """
    Quasi-static reach: ramp actuator rest lengths, warm-starting every equilibrium.

    Pull direction phi shortens actuator a by ``s cos(phi - 120 a deg)`` (lengthening the
    others); s grows by ``step`` until the forward statics fails (UNSTABLE/DIVERGED) or the
    end-effector jumps more than ``snap`` in one step (snap-through to another branch).
    Returns rows at the largest tilt along the ramp (phi deg, s mm, tilt deg, tilt direction
    deg, z mm, min and max actuator tension N), then why the ramp stopped, the last s (mm)
    and the ee height there (mm). A last row ramps all three equally (contraction).
    """
    from hedra_ik.forward_statics import ForwardStaticsError
    rows = []
    angles = np.array([0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0])
    cases = [(math.degrees(phi), -np.cos(phi - angles))
             for phi in np.linspace(0.0, 2.0 * math.pi, directions, endpoint=False)]
    cases.append(('all', -np.ones(3)))
    for label, pattern in cases:
        eq = uik.fs.solve_vectors(uik.passive_l0, uik.reference_l0, uik.ik.reference.config)
        best, reason, s_len, peak = eq, f'reached s = {longest * 1000:g} mm', 0.0, None
        for s_len in np.arange(step, longest + 1e-12, step):
            try:
                new = uik.fs.solve_vectors(uik.passive_l0, uik.reference_l0 + s_len * pattern,
                                           best)
            except ForwardStaticsError as exc:
                reason = exc.code
                break
            if np.linalg.norm(new.ee_position - best.ee_position) > snap:
                reason = 'snap-through'
                break
            best = new
            z = best.ee_rotation[:, 2]
            tilt = math.degrees(math.atan2(math.hypot(z[0], z[1]), z[2]))
            if peak is None or tilt > peak[2] + 1e-9:
                peak = (label, s_len * 1000, tilt, math.degrees(math.atan2(z[1], z[0])),
                        best.ee_position[2] * 1000, float(best.actuator_tensions.min()),
                        float(best.actuator_tensions.max()))
        rows.append(peak + (reason, (s_len - step) * 1000, best.ee_position[2] * 1000))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--samples', type=int, default=200, help='trajectory length')
    parser.add_argument('--goals', type=int, default=60, help='underactuated IK goals')
    parser.add_argument('--ros', action='store_true', help='also time estimate_node (rclpy)')
    parser.add_argument('--workspace', action='store_true',
                        help='only the quasi-static reach table of the prototype')
    args = parser.parse_args()
    if args.workspace:
        uik = UnderactuatedIK('prototype')
        print('| pull dir deg | largest tilt deg | toward deg | at s mm | ee z mm | '
              'min / max actuator N | ramp stopped by | last s mm | ee z there mm |')
        print('|---|---|---|---|---|---|---|---|---|')
        for row in workspace(uik):
            label, s_len, tilt, toward, z, t_lo, t_hi, why, last, z_last = row
            name = label if isinstance(label, str) else f'{label:.0f}'
            print(f'| {name} | {tilt:.1f} | {toward:.0f} | {s_len:.1f} | {z:.1f} | '
                  f'{t_lo:.1f} / {t_hi:.1f} | {why} | {last:.1f} | {z_last:.1f} |')
        return
    load0 = os.getloadavg()
    from tqdm import tqdm  # progress on stderr, one step per part: nothing inside the timing
    bar = tqdm(total=4 if args.ros else 3, desc='forward_statics_bench', unit='part',
               file=sys.stderr)
    bar.set_postfix_str('forward statics')
    uik = UnderactuatedIK('prototype')
    lengths = trajectory(uik, args.samples)
    rows = []
    fw, fc, fs_scipy = bench_forward(uik, lengths, rows)
    bar.update()
    bar.set_postfix_str('underactuated IK')
    ik, ik_scipy, ik_cold = bench_ik(uik, trajectory(uik, args.goals), rows)
    bar.update()
    bar.set_postfix_str('pose estimate')
    bench_estimate(uik, lengths, rows)
    bar.update()
    ros = None
    if args.ros:
        bar.set_postfix_str('estimate_node')
        ros = bench_ros(trajectory(uik, 500))
        bar.update()
    bar.close()
    load1 = os.getloadavg()
    print(f'Machine: nproc {os.cpu_count()}, {platform.processor() or platform.machine()}, '
          f'Python {platform.python_version()}, numpy {np.__version__}; load average '
          f'{" ".join(f"{v:.2f}" for v in load0)} at the start, '
          f'{" ".join(f"{v:.2f}" for v in load1)} at the end.')
    print()
    print('| what | calls | p50 ms | p99 ms | max ms | notes |')
    print('|---|---|---|---|---|---|')
    for name, count, p50, p99, top, note in rows:
        print(f'| {name} | {count} | {p50:.3f} | {p99:.3f} | {top:.3f} | {note} |')
    print()
    print(f'Ratios (p50): scipy BFGS / Newton cold {fs_scipy / fc:.1f}x, '
          f'/ Newton warm {fs_scipy / fw:.1f}x; least_squares-FD / underactuated IK '
          f'{ik_scipy / ik:.1f}x (goals in order), {ik_scipy / ik_cold:.1f}x (same goals '
          'cold).')
    if ros is not None:
        sent, got, rate = ros
        print(f'estimate_node over rclpy: {sent} JointState sent at 100 Hz over 5 s, {got} '
              f'PoseStamped received ({rate:.1f} Hz; keep-last-1 subscription, so a late '
              'estimate drops states instead of queueing them).')


if __name__ == '__main__':
    main()
