"""
``hedra-calibrate``: make the robot model match the robot it runs.

::

    hedra-calibrate excitation --profile prototype [--json]      # the poses to visit
    hedra-calibrate collect --sim --profile prototype --out run.yaml [--true-profile T.yaml]
    hedra-calibrate collect --ros --pose-topic /tracker/ee_pose --out run.yaml
    hedra-calibrate fit --profile prototype --data run.yaml --out calibrated.yaml
        [--report report.yaml] [--holdout 0.25] [--pretension groups|scale|none]
        [--fit k_active,k_rim,k_saddle,payload_mass,pretension,encoder_offsets]
        [--calibration driver_cal.yaml --calibration-out driver_cal_fitted.yaml]
        [--bringup prototype.yaml --bringup-out my_bringup.yaml]

``fit`` prints every parameter (nominal, fitted, standard error, whether the data determine
it), the condition number, and the held-out prediction error of the nominal and the fitted
model; it writes the calibrated profile (every node and CLI takes it as ``profile``) and,
given the driver's calibration, a copy whose ``rest_length_at_zero`` carries the fitted
encoder offsets, and given a bringup config, a copy whose nodes with a
``profile`` (ik_node, estimate_node, motion_node) run the calibrated profile (ik_node's
model fields set to the fitted values, which a parameters file would otherwise override)
and whose ``driver_node`` reads that calibration. Exit 0 on a fit, 1 when the fit did not
improve on the nominal model, 2 for bad input (one line naming the file and field).
"""

import argparse
import json
import math
import os
import sys

from hedra_common.text import help_text
import yaml

from hedra_ik.calibration import (calibrated_profile, Calibrator, excitation_sequence,
                                  PARAMETERS, PRETENSION_MODES, report_document)
from hedra_ik.calibration_data import CalibrationDataError, load_data


def _fit_list(text):
    names = [t.strip() for t in text.split(',') if t.strip()]
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown:
        raise argparse.ArgumentTypeError(f'unknown parameter {unknown[0]!r} (choose from '
                                         f'{", ".join(PARAMETERS)})')
    return names


def build_parser():
    """Return the argument parser of ``hedra-calibrate``."""
    parser = argparse.ArgumentParser(prog='hedra-calibrate', description=help_text(__doc__),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    fit = sub.add_parser('fit', help='fit the model to a run')
    fit.add_argument('--profile', default='prototype', help='nominal profile (name or YAML)')
    fit.add_argument('--data', required=True, help='run file (hedra.calibration_data/1)')
    fit.add_argument('--out', required=True, help='calibrated profile YAML to write')
    fit.add_argument('--name', help='name of the calibrated profile')
    fit.add_argument('--report', help='also write the report (YAML) here')
    fit.add_argument('--holdout', type=float, default=0.25,
                     help='fraction of samples held out for the prediction error (0..0.5)')
    fit.add_argument('--pretension', choices=PRETENSION_MODES, default='groups',
                     help='as-built pretension: per passive group, one scale, or fixed')
    fit.add_argument('--fit', type=_fit_list, default=list(PARAMETERS),
                     help='comma-separated parameters to fit (default: all)')
    fit.add_argument('--prior-scale', type=float, default=1.0,
                     help='multiplies the prior spreads (larger: weaker regularisation)')
    fit.add_argument('--max-iterations', type=int, default=30)
    fit.add_argument('--calibration', help="the driver's calibration (hedra.calibration/1) "
                     'the run was recorded with')
    fit.add_argument('--calibration-out', help='write it with the fitted encoder offsets')
    fit.add_argument('--bringup', help='a bringup config (e.g. hedra_bringup\'s '
                     'config/prototype.yaml)')
    fit.add_argument('--bringup-out', help='write it with every node that takes a profile '
                     '(ik_node, estimate_node, motion_node) on the calibrated one, and '
                     'driver_node on --calibration-out')
    fit.add_argument('--json', action='store_true', help='print the report as JSON')
    exc = sub.add_parser('excitation', help='print the excitation sequence (rest lengths)')
    exc.add_argument('--profile', default='prototype')
    exc.add_argument('--json', action='store_true')
    col = sub.add_parser('collect', help='run the excitation and record a run file')
    col.add_argument('--sim', action='store_true',
                     help='on a simulated robot in this process (hedra_sim, MuJoCo truth)')
    col.add_argument('--ros', action='store_true',
                     help='on a running graph: MoveTo goals to the motion layer, poses from '
                     '--pose-topic')
    col.add_argument('--pose-topic', default='/hedra/sim/ee_pose',
                     help='ros: the pose source (PoseStamped in hedra_base)')
    col.add_argument('--settle', type=float, default=2.0,
                     help='ros: s to wait after each goal is reached')
    col.add_argument('--move-timeout', type=float, default=60.0, help='ros: s per goal')
    col.add_argument('--speed', type=float, default=1.0,
                     help='ros: fraction of the calibrated cable speeds')
    col.add_argument('--position-sigma', type=float, default=5e-4,
                     help='ros: the pose source\'s position noise, m')
    col.add_argument('--orientation-sigma', type=float, default=math.radians(0.5),
                     help='ros: its orientation noise, rad')
    col.add_argument('--tension-sigma', type=float, default=0.5,
                     help='ros: the tensions\' noise (joint state effort), N')
    col.add_argument('--no-orientation', action='store_true',
                     help='ros: the pose source measures positions only')
    col.add_argument('--no-tensions', action='store_true',
                     help='ros: leave the joint states\' efforts out')
    col.add_argument('--profile', default='prototype', help='the nominal profile')
    col.add_argument('--true-profile', help='simulation: the "true" robot (default: the '
                     'nominal one perturbed as in --perturb)')
    col.add_argument('--perturb', default='representable',
                     choices=('none', 'representable', 'per_cable'),
                     help='simulation: how the true robot differs from the nominal one')
    col.add_argument('--seed', type=int, default=1, help='simulation: random seed')
    col.add_argument('--position-noise', type=float, default=2e-4,
                     help='simulation: pose source noise, m (per axis)')
    col.add_argument('--orientation-noise', type=float, default=math.radians(0.1),
                     help='simulation: pose source noise, rad (per axis)')
    col.add_argument('--out', required=True, help='run file to write')
    return parser


def _print_fit(result, out, args):
    print('\n'.join(result.table()))
    print(f'condition number {result.condition_number:.3g} (data Jacobian, columns in prior '
          f'spreads); reduced chi-square {result.chi2_reduced:.3g}; {result.iterations} '
          f'evaluations, {result.fit_time_s:.2f} s')
    if any(not d for d in result.determined.values()):
        weak = ', '.join(f'{k} {v:+.2f}' for k, v in result.weakest_direction.items())
        print(f'not determined by these data (held by the prior); weakest direction: {weak}')
    which = 'held-out' if result.held_out else 'fit (nothing held out)'
    for label, err in (('nominal', result.nominal_error), ('fitted', result.fitted_error)):
        line = (f'{which} {label:8s}: position rms {err["position_rms_mm"]:.3f} mm, max '
                f'{err["position_max_mm"]:.3f} mm')
        if 'orientation_rms_deg' in err:
            line += (f'; orientation rms {err["orientation_rms_deg"]:.3f} deg, max '
                     f'{err["orientation_max_deg"]:.3f} deg')
        print(line + f' ({err["samples"]} samples)')
    for name, value in result.encoder_offsets.items():
        print(f'encoder offset {name}: {value * 1000:+.3f} mm (add to its rest_length_at_zero)')
    print(f'wrote {out}')


def _write_calibration(path_in, path_out, offsets):
    with open(path_in, encoding='utf-8') as stream:
        doc = yaml.safe_load(stream)
    actuators = doc.get('actuators') if isinstance(doc, dict) else None
    if not isinstance(actuators, dict):
        raise CalibrationDataError(f'{path_in}: actuators: missing (not a driver '
                                   'calibration)')
    for name, offset in offsets.items():
        entry = actuators.get(name)
        if not isinstance(entry, dict) or not isinstance(entry.get('rest_length_at_zero'),
                                                         (int, float)):
            raise CalibrationDataError(f'{path_in}: actuators.{name}.rest_length_at_zero: '
                                       'missing')
        entry['rest_length_at_zero'] = float(entry['rest_length_at_zero']) + float(offset)
    with open(path_out, 'w', encoding='utf-8') as stream:
        stream.write(f'# {path_in} with the encoder offsets fitted by hedra-calibrate added '
                     'to rest_length_at_zero\n')
        yaml.safe_dump(doc, stream, sort_keys=False)


def _write_bringup(path_in, path_out, profile_path, fitted, calibration_path):
    with open(path_in, encoding='utf-8') as stream:
        doc = yaml.safe_load(stream)
    try:
        ik = doc['ik_node']['ros__parameters']
    except (KeyError, TypeError):
        raise CalibrationDataError(f'{path_in}: ik_node.ros__parameters: missing (not a '
                                   'bringup config)') from None
    # every node that takes a robot profile (ik_node, estimate_node, motion_node) gets it
    for section in doc.values():
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        if isinstance(params, dict) and 'profile' in params:
            params['profile'] = os.path.abspath(profile_path)
    for key, value in fitted.items():  # the file's own values would override the profile's
        target = ik
        parts = key.split('.')
        for part in parts[:-1]:
            target = target.setdefault(part, {})
        target[parts[-1]] = float(value)
    if calibration_path and isinstance(doc.get('driver_node'), dict):
        doc['driver_node'].setdefault('ros__parameters', {})['calibration_file'] = \
            os.path.abspath(calibration_path)
    with open(path_out, 'w', encoding='utf-8') as stream:
        stream.write(f'# {path_in} with the model fitted by hedra-calibrate\n')
        yaml.safe_dump(doc, stream, sort_keys=False)


def run_fit(args):
    """Run ``fit``; return the exit code."""
    data = load_data(args.data)
    calibrator = Calibrator(args.profile, data, fit=args.fit, pretension=args.pretension,
                            holdout=args.holdout, prior_scale=args.prior_scale)
    result = calibrator.fit(max_iterations=args.max_iterations)
    profile = calibrated_profile(args.profile, result, args.name)
    if args.calibration_out and not args.calibration:
        raise CalibrationDataError('--calibration-out: needs --calibration (the input)')
    if args.bringup_out and not args.bringup:
        raise CalibrationDataError('--bringup-out: needs --bringup (the input)')
    calibration_out = None
    if args.calibration:
        calibration_out = args.calibration_out or args.calibration + '.fitted.yaml'
        _write_calibration(args.calibration, calibration_out, result.encoder_offsets)
    with open(args.out, 'w', encoding='utf-8') as stream:
        stream.write(f'# calibrated by hedra-calibrate fit from {args.data} (profile '
                     f'{args.profile}); load it as the profile of every node and CLI\n')
        yaml.safe_dump(profile, stream, sort_keys=False)
    if args.bringup:
        _write_bringup(args.bringup, args.bringup_out or args.bringup + '.fitted.yaml',
                       args.out, result.profile_overrides, calibration_out)
    report = report_document(result, args.data, args.profile)
    if args.report:
        with open(args.report, 'w', encoding='utf-8') as stream:
            yaml.safe_dump(report, stream, sort_keys=False)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        _print_fit(result, args.out, args)
    improved = result.fitted_error['position_rms_mm'] <= \
        result.nominal_error['position_rms_mm']
    return 0 if improved else 1


def run_excitation(args):
    """Print the excitation sequence and the nominal model's pose at each target."""
    from hedra_ik.calibration import build_estimator, follow_path
    estimator = build_estimator(args.profile, {})
    seq = excitation_sequence(estimator.uik.reference_l0)
    prediction = follow_path(estimator, seq)
    names = estimator.model.actuator_names
    rows = []
    for l0, eq in zip(seq, prediction.equilibria):
        rows.append({'actuator_rest_lengths': [float(v) for v in l0],
                     'predicted_position': [float(v) for v in eq.ee_position],
                     'predicted_orientation_xyzw': [float(v) for v in eq.ee_quat]})
    if args.json:
        print(json.dumps({'actuators': names, 'targets': rows}))
        return 0
    print(' '.join(f'{n:>8s}' for n in names) + '   predicted x y z (mm), in visiting order')
    for row in rows:
        print(' '.join(f'{v:8.5f}' for v in row['actuator_rest_lengths']) + '   '
              + ' '.join(f'{1000 * v:8.3f}' for v in row['predicted_position']))
    return 0


def run_collect_ros(args):
    """Run ``collect --ros``: the excitation's nominal poses as MoveTo goals."""
    from hedra_ik.calibrate_ros import collect_ros
    from hedra_ik.calibration import build_estimator, follow_path
    from hedra_ik.calibration_data import data_document, write_data
    estimator = build_estimator(args.profile, {})
    prediction = follow_path(estimator, excitation_sequence(estimator.uik.reference_l0))
    targets = [(eq.ee_position.tolist(), eq.ee_quat.tolist())
               for eq in prediction.equilibria]
    samples, estimates, refused = collect_ros(
        targets, estimator.model.actuator_names, args.pose_topic, args.settle,
        args.move_timeout, not args.no_orientation, not args.no_tensions, args.speed,
        log=lambda text: print(text, file=sys.stderr))
    if not samples:
        raise CalibrationDataError('no MoveTo goal was reached: ' + '; '.join(refused[:3]))
    doc = data_document(estimator.model.actuator_names, samples, args.position_sigma,
                        args.orientation_sigma, args.tension_sigma,
                        pose_source=args.pose_topic,
                        extra={'estimates': estimates, 'refused': refused})
    write_data(args.out, doc)
    print(f'wrote {args.out}: {len(samples)} samples, {len(refused)} goals not reached')
    return 0


def run_collect(args):
    """Run ``collect`` on a running graph (--ros) or a simulated robot (--sim)."""
    if args.ros == args.sim:
        print('hedra-calibrate collect: choose one of --ros (a running graph) or --sim',
              file=sys.stderr)
        return 2
    if args.ros:
        return run_collect_ros(args)
    try:
        from hedra_sim.calibration_run import collect_simulated
    except ImportError as exc:
        print(f'hedra-calibrate collect --sim: needs hedra_sim ({exc})', file=sys.stderr)
        return 2
    doc = collect_simulated(args.profile, true_profile=args.true_profile,
                            perturb=args.perturb, seed=args.seed,
                            position_noise=args.position_noise,
                            orientation_noise=args.orientation_noise)
    from hedra_ik.calibration_data import write_data
    write_data(args.out, doc)
    print(f'wrote {args.out}: {len(doc["samples"])} samples')
    return 0


def main(argv=None):
    """Entry point; return the exit code."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'fit':
            return run_fit(args)
        if args.command == 'excitation':
            return run_excitation(args)
        return run_collect(args)
    except (CalibrationDataError, ValueError, OSError) as exc:
        print(f'hedra-calibrate {args.command}: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
