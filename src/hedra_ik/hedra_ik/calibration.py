"""
Calibration: fit the robot model's physical parameters to measured poses.

The measurement model: a sample's encoders report actuator rest lengths ``L_enc``; the
robot's clustered rest lengths are ``L_enc + d`` (``d`` the encoder zero offsets, one per
actuator: what homing in the upright pose got wrong); the end-effector settles where the
forward statics (:class:`hedra_ik.forward_statics.ForwardStatics`) of the model with
parameters ``theta`` puts it, followed along the samples' path from upright
(:class:`hedra_ik.pose_estimate.PoseEstimator`). The pose source measures that pose with
noise ``position_sigma`` / ``orientation_sigma``; motor currents measure the actuator
tensions with ``tension_sigma``.

Parameters (:data:`PARAMETERS`; each has a nominal value from the profile, bounds and a
prior spread that regularises the fit toward the nominal):

- ``k_active``, ``k_rim``, ``k_saddle``: effective stiffness of the actuated cables'
  segments, the passive rim cables and the saddle cables (fitted as log scale factors);
- ``payload_mass``: the end-effector payload;
- the as-built pretension, either ``q_min`` (one scale: the reference solution's force
  density bound, which sets every passive cable's as-built stretch) or per passive group
  ``as_built_offsets.saddle`` and ``as_built_offsets.rim`` (every cable of the group
  longer by that much than the reference solution says); the two are nearly the same
  motion of the model, so one or the other is fitted, never both;
- ``encoder_offset.<actuator>``: ``d`` above.

The fit minimises ``sum (residual / sigma)^2 + sum ((theta - nominal) / prior)^2`` with
scipy's bounded trust-region least squares; the Jacobian is by forward differences of
equilibria warm-started from the last ones. What it reports (:class:`FitResult`): every
parameter's value, nominal, standard error (from the Gauss-Newton covariance scaled by the
reduced chi-square) and whether the data determine it (the posterior spread below half
the prior's; otherwise it is held by the prior), the condition number of the data
Jacobian (columns scaled by the prior spread) and its weakest direction, and the held-out
prediction error of the nominal and the fitted model.
"""

from dataclasses import dataclass, field
import math
import time

import numpy as np
from scipy.linalg.lapack import dpotrs
from scipy.optimize import least_squares

from hedra_ik.calibration_data import (CalibrationDataError, check_against,
                                       check_sufficient)
from hedra_ik.forward_statics import ForwardStaticsError, log_so3
from hedra_ik.pose_estimate import PoseEstimator
from hedra_ik.profiles import flat_fields, load_profile
from hedra_ik.solver import IKSolver
from hedra_ik.underactuated import UnderactuatedIK

REPORT_SCHEMA = 'hedra.calibration_report/1'
PRETENSION_MODES = ('groups', 'scale', 'none')
DETERMINED_RATIO = 0.5  # posterior / prior spread below this: the data determine it


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter: ``value = nominal * exp(z)`` (log) or ``nominal + z``."""

    name: str
    nominal: float
    log: bool
    prior: float  # spread of z (log units or SI)
    low: float  # bounds of z
    high: float
    unit: str

    def value(self, z):
        """Return the physical value for the fit coordinate ``z``."""
        return self.nominal * math.exp(z) if self.log else self.nominal + z

    def coordinate(self, value):
        """Return ``z`` for a physical value."""
        return math.log(value / self.nominal) if self.log else value - self.nominal

    def std_error(self, z, sigma_z):
        """Return the standard error in physical units for a spread ``sigma_z`` of z."""
        return self.value(z) * sigma_z if self.log else sigma_z


PARAMETERS = ('k_active', 'k_rim', 'k_saddle', 'payload_mass', 'pretension', 'encoder_offsets')


def effective_k_active(profile):
    """Return the stiffness of the actuated segments (``k_active``, 0 = ``k_rim``)."""
    return float(profile['k_active']) or float(profile['k_rim'])


def make_parameters(profile, actuator_names, fit=PARAMETERS, pretension='groups',
                    prior_scale=1.0):
    """
    Return the :class:`Parameter` list to fit.

    :param fit: which of :data:`PARAMETERS`
    :param pretension: ``groups`` (as-built offsets per passive group), ``scale``
        (``q_min``) or ``none``
    :param prior_scale: multiplies every prior spread (larger: weaker regularisation)
    """
    unknown = sorted(set(fit) - set(PARAMETERS))
    if unknown:
        raise ValueError(f'fit: unknown parameter {unknown[0]!r} (choose from '
                         f'{", ".join(PARAMETERS)})')
    if pretension not in PRETENSION_MODES:
        raise ValueError(f'pretension: must be one of {PRETENSION_MODES}, got {pretension!r}')
    s = float(prior_scale)
    stiff = (math.log(2.0) * s, math.log(0.2), math.log(5.0), 'N/m')
    out = []
    if 'k_active' in fit:
        out.append(Parameter('k_active', effective_k_active(profile), True, *stiff))
    for key in ('k_rim', 'k_saddle'):
        if key in fit:
            out.append(Parameter(key, float(profile[key]), True, *stiff))
    if 'payload_mass' in fit:
        mass = float(profile['payload_mass'])
        out.append(Parameter('payload_mass', mass, False, 0.2 * s, -mass,
                             max(1.0, 2.0 * mass), 'kg'))
    if 'pretension' in fit and pretension == 'scale':
        out.append(Parameter('q_min', float(profile['q_min']), True, math.log(2.0) * s,
                             math.log(0.1), math.log(10.0), 'N/m'))
    if 'pretension' in fit and pretension == 'groups':
        for kind in ('saddle', 'rim'):
            key = f'as_built_offsets.{kind}'
            nominal = float(profile['as_built_offsets'][kind])
            out.append(Parameter(key, nominal, False, 0.002 * s, -0.01 - nominal,
                                 0.01 - nominal, 'm'))
    if 'encoder_offsets' in fit:
        for name in actuator_names:
            out.append(Parameter(f'encoder_offset.{name}', 0.0, False, 0.005 * s, -0.02,
                                 0.02, 'm'))
    return out


def split_values(parameters, z):
    """Return (profile overrides, encoder offsets {actuator: m}) for fit coordinates z."""
    overrides, offsets = {}, {}
    for par, zi in zip(parameters, z):
        value = par.value(float(zi))
        if par.name.startswith('encoder_offset.'):
            offsets[par.name.split('.', 1)[1]] = value
        else:
            overrides[par.name] = value
    return overrides, offsets


def build_estimator(profile, overrides):
    """Return a :class:`PoseEstimator` of ``profile`` with ``overrides`` (fresh model)."""
    data = load_profile(profile, overrides)
    return PoseEstimator(UnderactuatedIK(IKSolver(data)))


@dataclass
class Prediction:
    """Model equilibria of every sample (None where forward statics failed)."""

    equilibria: list
    failures: int


def follow_path(estimator, rest_lengths):
    """
    Return the :class:`Prediction` along the samples' path from upright.

    Each sample's equilibrium is followed from the last (``PoseEstimator.estimate``); a
    failed sample is None and the path continues from the last good one.
    """
    estimator.reset()
    eqs, failures = [], 0
    for l0 in rest_lengths:
        est = estimator.estimate(l0)
        if est.ok:
            eqs.append(est.equilibrium)
        else:
            eqs.append(None)
            failures += 1
    return Prediction(eqs, failures)


def warm_prediction(estimator, rest_lengths, previous, branch_tol=0.005):
    """
    Return the equilibria for slightly changed parameters, each from its previous one.

    Falls back to :func:`follow_path` when a sample fails or moves more than
    ``branch_tol`` (another branch).
    """
    fs = estimator.uik.fs
    passive = estimator.uik.passive_l0
    eqs = []
    for l0, old in zip(rest_lengths, previous.equilibria):
        if old is None:
            return follow_path(estimator, rest_lengths)
        try:
            new = fs.solve_vectors(passive, l0, old)
        except ForwardStaticsError:
            return follow_path(estimator, rest_lengths)
        if float(np.linalg.norm(new.ee_position - old.ee_position)) > branch_tol:
            return follow_path(estimator, rest_lengths)
        eqs.append(new)
    return Prediction(eqs, 0)


@dataclass
class LinearisedEquilibrium:
    """An equilibrium moved by one Newton step to nearby parameters (for the Jacobian)."""

    ee_position: np.ndarray
    ee_rotation: np.ndarray
    actuator_tensions: np.ndarray


def newton_prediction(estimator, rest_lengths, previous):
    """
    Return the equilibria for slightly changed parameters by one Newton step from each.

    The step ``-H^-1 g`` (``g`` the new model's net forces at the old equilibrium, ``H``
    the old Hessian) is the first-order change of the equilibrium (implicit
    differentiation), so differences against ``previous`` are the Jacobian's columns
    without a full forward-statics solve per sample.
    """
    fs = estimator.uik.fs
    passive = estimator.uik.passive_l0
    model = estimator.model
    ee_local = model.ee_orientation_local()
    out = []
    for l0, old in zip(rest_lengths, previous.equilibria):
        if old is None:
            return warm_prediction(estimator, rest_lengths, previous)
        ev = fs.evaluate(old.rotations, old.positions, passive, l0, hessian=False)
        if old.chol is not None:
            step = -dpotrs(old.chol, ev.gradient, lower=0)[0]
        else:
            step = -np.linalg.solve(old.hessian, ev.gradient)
        # parameter steps are tiny: the trust-region clip of displace() never binds here
        rot, pos = fs.displace(old, step)
        moved = fs.evaluate(rot, pos, passive, l0, hessian=False)
        out.append(LinearisedEquilibrium(pos[-1] + rot[-1][:, 2] * model.h,
                                         rot[-1] @ ee_local, moved.actuator_tensions))
    return Prediction(out, 0)


def pose_errors(data, prediction, indices):
    """Return (position errors m, orientation errors rad or None) at ``indices``."""
    pos, ori = [], []
    for i in indices:
        eq, s = prediction.equilibria[i], data.samples[i]
        if eq is None:
            pos.append(float('inf'))
            ori.append(float('inf'))
            continue
        pos.append(float(np.linalg.norm(eq.ee_position - s.position)))
        if s.rotation is not None:
            ori.append(float(np.linalg.norm(log_so3(eq.ee_rotation @ s.rotation.T))))
    return np.array(pos), (np.array(ori) if ori and any(
        data.samples[i].rotation is not None for i in indices) else None)


def error_summary(data, prediction, indices):
    """Return ``{'position_rms_mm', 'position_max_mm', 'orientation_rms_deg', ...}``."""
    pos, ori = pose_errors(data, prediction, indices)
    out = {'samples': len(indices),
           'position_rms_mm': float(np.sqrt(np.mean(pos ** 2))) * 1000.0,
           'position_max_mm': float(np.max(pos)) * 1000.0}
    if ori is not None:
        out['orientation_rms_deg'] = math.degrees(float(np.sqrt(np.mean(ori ** 2))))
        out['orientation_max_deg'] = math.degrees(float(np.max(ori)))
    return out


def holdout_split(n_samples, holdout=0.25):
    """
    Return (fit indices, held-out indices): every k-th sample held out (k = 1 / holdout).

    :param holdout: fraction held out, 0 (none) to 0.5
    """
    if not 0.0 <= holdout <= 0.5:
        raise ValueError(f'holdout: must be in [0, 0.5], got {holdout:g}')
    if holdout == 0.0:
        return list(range(n_samples)), []
    every = max(2, int(round(1.0 / holdout)))
    held = [i for i in range(n_samples) if i % every == every - 1]
    return [i for i in range(n_samples) if i not in set(held)], held


@dataclass
class FitResult:
    """What :func:`fit` found (see the module docstring)."""

    parameters: list
    z: np.ndarray
    values: dict
    nominal: dict
    std_errors: dict
    determined: dict
    condition_number: float
    weakest_direction: dict
    nominal_error: dict  # held-out (or fit set when nothing is held out)
    fitted_error: dict
    nominal_fit_error: dict
    fitted_fit_error: dict
    chi2_reduced: float
    iterations: int
    fit_time_s: float
    message: str
    profile_overrides: dict
    encoder_offsets: dict
    fit_indices: list
    held_out: list
    extra: dict = field(default_factory=dict)

    def table(self):
        """Return printable lines: every parameter, nominal, fitted, std error, status."""
        lines = [f'{"parameter":26s} {"nominal":>12s} {"fitted":>12s} {"std err":>10s}  '
                 'determined']
        for par in self.parameters:
            lines.append(f'{par.name:26s} {self.nominal[par.name]:12.6g} '
                         f'{self.values[par.name]:12.6g} {self.std_errors[par.name]:10.3g}  '
                         f'{"yes" if self.determined[par.name] else "no (prior)"} '
                         f'[{par.unit}]')
        return lines


class Calibrator:
    """Fit the parameters of one profile to one run (see the module docstring)."""

    def __init__(self, profile, data, fit=PARAMETERS, pretension='groups', holdout=0.25,
                 prior_scale=1.0, fd_step=1e-3):
        """
        Check the data against the profile and prepare the parameters.

        :param profile: the nominal profile (name, YAML path or dict)
        :param data: :class:`hedra_ik.calibration_data.CalibrationData`
        :param fd_step: forward-difference step, in prior spreads of each parameter
        :raises CalibrationDataError: bad or insufficient data
        :raises ValueError: a bad profile or option
        """
        self.profile = load_profile(profile)
        if self.profile.get('ik') != 'underactuated' or \
                self.profile['actuation'] != 'prototype':
            raise ValueError(f'profile {self.profile["name"]!r}: calibration needs a '
                             'clustered-actuator robot with the underactuated IK '
                             '(e.g. prototype)')
        self.data = data
        self.nominal_estimator = build_estimator(self.profile, {})
        check_against(data, self.nominal_estimator.model.actuator_names)
        self.parameters = make_parameters(self.profile, data.actuators, fit, pretension,
                                          prior_scale)
        self.fit_indices, self.held_out = holdout_split(len(data.samples), holdout)
        check_sufficient(data, self.fit_indices, len(self.parameters))
        self.rest_lengths = data.rest_lengths()
        self.fd_step = fd_step
        self.prior = np.array([p.prior for p in self.parameters])
        self._cache = {}  # tuple(z) -> (estimator, prediction)
        self._last = None
        self.evaluations = 0

    # ------------------------------------------------------------------ model
    def _physical(self, offsets):
        d = np.array([offsets.get(a, 0.0) for a in self.data.actuators])
        return self.rest_lengths + d

    def predict(self, z, warm=None, linearised=False):
        """
        Return (estimator, :class:`Prediction`) for fit coordinates ``z``.

        :param warm: a prediction at nearby coordinates to start every sample from
        :param linearised: one Newton step from ``warm`` instead of a full solve
        """
        key = (tuple(float(v) for v in z), linearised)
        if key in self._cache:
            return self._cache[key]
        overrides, offsets = split_values(self.parameters, z)
        estimator = build_estimator(self.profile, overrides)
        l0 = self._physical(offsets)
        self.evaluations += 1
        if warm is not None and linearised:
            prediction = newton_prediction(estimator, l0, warm)
        elif warm is not None:
            prediction = warm_prediction(estimator, l0, warm)
        else:
            prediction = follow_path(estimator, l0)
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = (estimator, prediction)
        return estimator, prediction

    def data_residuals(self, prediction):
        """Return the weighted residuals of the fit samples (dimensionless)."""
        data = self.data
        rows = []
        for i in self.fit_indices:
            eq, s = prediction.equilibria[i], data.samples[i]
            n = 3 + (3 if s.rotation is not None else 0) + \
                (len(s.actuator_rest_lengths) if s.actuator_tensions is not None else 0)
            if eq is None:
                rows.append(np.full(n, 1e3))  # no equilibrium: far off
                continue
            rows.append((eq.ee_position - s.position) / data.position_sigma)
            if s.rotation is not None:
                rows.append(log_so3(eq.ee_rotation @ s.rotation.T) / data.orientation_sigma)
            if s.actuator_tensions is not None:
                rows.append((eq.actuator_tensions - s.actuator_tensions) / data.tension_sigma)
        return np.concatenate(rows)

    def _u_to_z(self, u):
        return np.asarray(u, dtype=float) * self.prior

    def _fun(self, u):
        z = self._u_to_z(u)
        _, prediction = self.predict(z, self._last)
        if prediction.failures == 0:
            self._last = prediction
        return np.concatenate([self.data_residuals(prediction), u])

    def _jac(self, u):
        z = self._u_to_z(u)
        _, base = self.predict(z, self._last)
        r0 = self.data_residuals(base)
        jac = np.zeros((len(r0) + len(u), len(u)))
        for j in range(len(u)):
            step = self.fd_step
            u2 = np.array(u, dtype=float)
            if u2[j] + step > self._upper[j]:
                step = -step
            u2[j] += step
            _, pred = self.predict(self._u_to_z(u2), base, linearised=True)
            jac[:len(r0), j] = (self.data_residuals(pred) - r0) / step
        jac[len(r0):] = np.eye(len(u))
        return jac

    # ------------------------------------------------------------------ fit
    def fit(self, max_iterations=30):
        """
        Run the least squares from the nominal values; return :class:`FitResult`.

        :raises CalibrationDataError: when the nominal model has no equilibrium for most
            samples (the data do not belong to this profile)
        """
        start = time.perf_counter()
        n = len(self.parameters)
        z0 = np.zeros(n)
        _, nominal = self.predict(z0)
        if nominal.failures > len(self.data.samples) // 2:
            raise CalibrationDataError(
                f'{self.data.source}: samples: the nominal model has no stable equilibrium '
                f'for {nominal.failures} of {len(self.data.samples)} samples (wrong profile '
                'or actuator order?)')
        self._last = nominal if nominal.failures == 0 else None
        self._lower = np.array([p.low for p in self.parameters]) / self.prior
        self._upper = np.array([p.high for p in self.parameters]) / self.prior
        sol = least_squares(self._fun, np.zeros(n), jac=self._jac,
                            bounds=(self._lower, self._upper), method='trf',
                            x_scale=1.0, max_nfev=max_iterations, xtol=1e-8, ftol=1e-10,
                            gtol=1e-10)
        u = sol.x
        z = self._u_to_z(u)
        _, fitted = self.predict(z, self._last)
        result = self._report(z, u, nominal, fitted, sol)
        result.fit_time_s = time.perf_counter() - start
        return result

    def _report(self, z, u, nominal, fitted, sol):
        params = self.parameters
        jac = self._jac(u)
        m = len(jac) - len(u)
        jd = jac[:m]
        r = self.data_residuals(fitted)
        dof = max(1, m - len(u))
        chi2 = float(r @ r) / dof
        info = jd.T @ jd
        cov = np.linalg.pinv(info + np.eye(len(u))) * max(chi2, 1.0)
        sigma_u = np.sqrt(np.maximum(np.diag(cov), 0.0))
        sv = np.linalg.svd(jd, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float('inf')
        evals, evecs = np.linalg.eigh(info)
        weakest = {p.name: float(v) for p, v in zip(params, evecs[:, 0]) if abs(v) > 0.1}
        values = {p.name: p.value(float(zi)) for p, zi in zip(params, z)}
        nominal_values = {p.name: p.value(0.0) for p in params}
        std = {p.name: p.std_error(float(zi), float(su * p.prior))
               for p, zi, su in zip(params, z, sigma_u)}
        determined = {p.name: bool(su < DETERMINED_RATIO) for p, su in zip(params, sigma_u)}
        test = self.held_out or self.fit_indices
        overrides, offsets = split_values(params, z)
        return FitResult(
            params, z, values, nominal_values, std, determined, cond, weakest,
            error_summary(self.data, nominal, test), error_summary(self.data, fitted, test),
            error_summary(self.data, nominal, self.fit_indices),
            error_summary(self.data, fitted, self.fit_indices), chi2, int(sol.nfev), 0.0,
            str(sol.message), overrides, offsets, list(self.fit_indices),
            list(self.held_out), {'evaluations': self.evaluations,
                                  'failures_fitted': fitted.failures})


def fit(profile, data, **options):
    """Fit ``data`` (:class:`CalibrationData`) from ``profile``; return :class:`FitResult`."""
    fit_options = {k: options.pop(k) for k in ('max_iterations',) if k in options}
    return Calibrator(profile, data, **options).fit(**fit_options)


def _nest(flat):
    out = {}
    for key, value in flat.items():
        target = out
        parts = key.split('.')
        for part in parts[:-1]:
            target = target.setdefault(part, {})
        target[parts[-1]] = value
    return out


def calibrated_profile(profile, result, name=None):
    """
    Return the calibrated profile as a dict for YAML: every field explicit, fitted ones set.

    The encoder offsets are not profile fields (they belong to the driver's calibration:
    add each to its actuator's ``rest_length_at_zero``).
    """
    base = load_profile(profile)
    fitted = load_profile(base, result.profile_overrides)
    flat = flat_fields(fitted)
    doc = {'base': 'prototype' if fitted['actuation'] == 'prototype' else 'paper_sim',
           'name': name or f'{base["name"]}_calibrated'}
    if 'ik' in fitted:
        doc['ik'] = fitted['ik']
    doc.update(_nest(flat))
    doc['gravity'] = list(fitted['gravity'])
    load_profile(doc)  # never write what does not load
    return doc


def report_document(result, data_source, profile_name):
    """Return the ``hedra.calibration_report/1`` dict of a fit."""
    return {
        'schema': REPORT_SCHEMA,
        'data': data_source,
        'profile': profile_name,
        'parameters': [{'name': p.name, 'unit': p.unit, 'nominal': result.nominal[p.name],
                        'fitted': result.values[p.name],
                        'std_error': result.std_errors[p.name],
                        'determined': result.determined[p.name]}
                       for p in result.parameters],
        'encoder_offsets': dict(result.encoder_offsets),
        'condition_number': result.condition_number,
        'weakest_direction': dict(result.weakest_direction),
        'chi2_reduced': result.chi2_reduced,
        'held_out_samples': list(result.held_out),
        'prediction_error': {'held_out': {'nominal': result.nominal_error,
                                          'fitted': result.fitted_error},
                             'fit': {'nominal': result.nominal_fit_error,
                                     'fitted': result.fitted_fit_error}},
        'fit_time_s': result.fit_time_s,
        'iterations': result.iterations,
        'message': result.message,
    }


def excitation_sequence(reference_l0, tilt=(0.0025, 0.005), directions=6,
                        contraction=(0.0, 0.004, 0.008)):
    """
    Return actuator rest-length targets (k, 3) of a safe excitation: small tilts, contraction.

    At each common shortening ``c`` (m): the centre, then for every tilt direction
    ``phi`` (``directions`` of them around the circle) the tilts of amplitude ``tilt``
    (actuator a shortened by ``s cos(phi - 120 a deg)``, so the end-effector tilts about
    1 deg per 4 mm on the prototype, every cable taut). The order is the visiting order.
    """
    ref = np.asarray(reference_l0, dtype=float)
    if ref.size != 3:
        raise ValueError('excitation_sequence: needs three actuators')
    angles = np.array([0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0])
    out = []
    for c in contraction:
        centre = ref - c
        out.append(centre)
        for phi in np.arange(directions) * 2.0 * math.pi / directions:
            pattern = -np.cos(phi - angles)
            for s in tilt:
                out.append(centre + s * pattern)
    return np.array(out)
