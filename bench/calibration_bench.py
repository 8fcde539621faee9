#!/usr/bin/env python3
"""
Calibration benchmark: fit time and held-out accuracy on a simulated "true" prototype.

    python bench/calibration_bench.py [--seeds 1 2] [--cases representable per_cable]

For every case and seed: a true robot is made by perturbing the ``prototype`` profile
(``hedra_sim.calibration_run``: stiffnesses +-20 %, payload +-50 g, passive groups
+-0.3 mm as built, encoder zero offsets up to 3 mm; ``per_cable`` adds +-0.2 mm to every
passive cable on its own, which the fit cannot represent), its MuJoCo model is moved
through the excitation sequence (39 poses) and its ground-truth pose recorded with noise
(0.2 mm and 0.1 deg per axis, tensions 0.2 N). ``hedra_ik.calibration`` fits from the
nominal profile with every fourth pose held out. Reported on the held-out poses, against
the noise-free ground truth: the baseline (the nominal model, same run) and the fitted
model's position and orientation errors and their ratio; the fit time (wall and CPU); the
recovered parameters against the true ones. ``position-only`` fits the same run without
orientations and tensions.
"""

import argparse
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'hedra_ik'))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'hedra_sim'))

from hedra_ik.calibration import Calibrator  # noqa: E402
from hedra_ik.calibration_data import parse_data  # noqa: E402
from hedra_ik.forward_statics import log_so3  # noqa: E402
from hedra_ik.kinematics import quat_to_matrix  # noqa: E402
from hedra_sim.calibration_run import collect_simulated  # noqa: E402


def truth_errors(prediction, truth_poses, indices):
    """Return (position errors mm, orientation errors deg) against the noise-free truth."""
    pos, ori = [], []
    for i in indices:
        eq, t = prediction.equilibria[i], truth_poses[i]
        pos.append(1000.0 * float(np.linalg.norm(eq.ee_position - np.array(t['position']))))
        rot = quat_to_matrix(np.array(t['orientation_xyzw']))
        ori.append(math.degrees(float(np.linalg.norm(log_so3(eq.ee_rotation @ rot.T)))))
    return np.array(pos), np.array(ori)


def strip(doc):
    """Return the run without orientations and tensions (position-only pose source)."""
    out = dict(doc)
    keep = ('actuator_rest_lengths', 'position', 'label')
    out['samples'] = [{k: v for k, v in s.items() if k in keep} for s in doc['samples']]
    return out


def run_case(case, seed, bar):
    """Collect, fit, evaluate one case; return a dict of results (two steps of ``bar``)."""
    perturb = 'per_cable' if case == 'per_cable' else 'representable'
    bar.set_postfix_str(f'{case} seed {seed}: collect')  # outside the timed intervals
    t0 = time.perf_counter()
    doc = collect_simulated('prototype', perturb=perturb, seed=seed)
    collect_s = time.perf_counter() - t0
    bar.update(1)
    bar.set_postfix_str(f'{case} seed {seed}: fit')
    if case == 'position-only':
        doc = strip(doc)
    data = parse_data(doc, f'{case} seed {seed}')
    wall, cpu = time.perf_counter(), time.process_time()
    cal = Calibrator('prototype', data)
    result = cal.fit()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    bar.update(1)
    truth = doc['truth']
    _, nominal = cal.predict(np.zeros(len(cal.parameters)))
    _, fitted = cal.predict(result.z)
    n_pos, n_ori = truth_errors(nominal, truth['poses'], result.held_out)
    f_pos, f_ori = truth_errors(fitted, truth['poses'], result.held_out)
    true_values = dict(truth['overrides'])
    true_values.update({f'encoder_offset.{a}': d for a, d in truth['encoder_offsets'].items()})
    return {'case': case, 'seed': seed, 'collect_s': collect_s, 'fit_wall_s': wall,
            'fit_cpu_s': cpu, 'evaluations': result.extra['evaluations'],
            'held_out': len(result.held_out), 'samples': len(data.samples),
            'nominal': (float(np.sqrt(np.mean(n_pos ** 2))), float(n_pos.max()),
                        float(np.sqrt(np.mean(n_ori ** 2))), float(n_ori.max())),
            'fitted': (float(np.sqrt(np.mean(f_pos ** 2))), float(f_pos.max()),
                       float(np.sqrt(np.mean(f_ori ** 2))), float(f_ori.max())),
            'result': result, 'true': true_values, 'unsettled': truth['unsettled']}


def main():
    """Run the cases and print markdown tables."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, nargs='+', default=[1, 2])
    parser.add_argument('--cases', nargs='+',
                        default=['representable', 'position-only', 'per_cable'])
    args = parser.parse_args()
    print(f'# calibration bench {time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())} UTC, '
          f'{platform.machine()}, nproc {os.cpu_count()}, Python {platform.python_version()}, '
          f'load {os.getloadavg()[0]:.2f}')
    from tqdm import tqdm  # progress on stderr (collect and fit per run); tables on stdout
    plan = [(case, seed) for case in args.cases for seed in args.seeds]
    with tqdm(total=2 * len(plan), desc='calibration_bench', unit='step',
              file=sys.stderr) as bar:
        runs = [run_case(case, seed, bar) for case, seed in plan]
    print('\n| case | seed | held-out | nominal pos rms / max mm | fitted pos rms / max mm | '
          'ratio (rms) | nominal ori rms / max deg | fitted ori rms / max deg | ratio (rms) | '
          'fit wall s (CPU s) | evaluations |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for r in runs:
        n, f = r['nominal'], r['fitted']
        print(f'| {r["case"]} | {r["seed"]} | {r["held_out"]} of {r["samples"]} | '
              f'{n[0]:.3f} / {n[1]:.3f} | {f[0]:.3f} / {f[1]:.3f} | {n[0] / f[0]:.1f}x | '
              f'{n[2]:.3f} / {n[3]:.3f} | {f[2]:.3f} / {f[3]:.3f} | {n[2] / f[2]:.1f}x | '
              f'{r["fit_wall_s"]:.2f} ({r["fit_cpu_s"]:.2f}) | {r["evaluations"]} |')
    for r in runs:
        res = r['result']
        print(f'\n{r["case"]}, seed {r["seed"]} (collect {r["collect_s"]:.1f} s, unsettled '
              f'{r["unsettled"]}; condition number {res.condition_number:.3g}, reduced '
              f'chi-square {res.chi2_reduced:.3g}):\n')
        print('| parameter | nominal | true | fitted | std error | error / std error | '
              'determined |')
        print('|---|---|---|---|---|---|---|')
        for par in res.parameters:
            true = r['true'].get(par.name, par.nominal)
            fitted, se = res.values[par.name], res.std_errors[par.name]
            print(f'| {par.name} | {par.nominal:.6g} | {true:.6g} | {fitted:.6g} | {se:.3g} | '
                  f'{(fitted - true) / se if se > 0 else float("nan"):+.2f} | '
                  f'{"yes" if res.determined[par.name] else "no"} |')


if __name__ == '__main__':
    main()
