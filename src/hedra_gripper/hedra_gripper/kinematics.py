"""
Kinematics and statics of the HEDRA three-jaw gripper (plain Python, no rclpy).

Geometry assumed (see also ``README.md`` of this package)
---------------------------------------------------------
The paper gives four numbers for the mechanism: a link L1 = 72.45 mm, a link
L2 = 23 mm, a ground link of 54 mm and a spring that is 35 mm free and 15 mm
long when the gripper is fully closed (and a mass of 280 g).  It does not give a
drawing with dimensions, so this module *assumes* the following mechanism and
keeps every other dimension a geometry parameter marked "assumed":

* Three identical fingers at 120 degrees about the gripper axis.  Each finger
  lives in its own radial plane: ``x`` radially outward, ``z`` along the axis
  toward the object, origin on the axis in the palm plane.
* The ground link (54 mm) is the palm triangle's side, the distance between two
  finger pivots, so each finger pivot ``O`` sits at ``r_O = 54 mm / sqrt(3)``
  from the axis.
* The finger is a rigid bell crank pivoting at ``O``: its long arm (L1) runs
  from ``O`` to the fingertip ``T`` at angle ``theta`` from ``+z`` (positive
  outward, i.e. open); its short lever of length ``b`` (assumed) points from
  ``O`` at a fixed angle ``beta`` (assumed) to the finger's direction and
  carries the pin ``B``.
* One central slider runs along the axis below the palm.  A coupler (L2) joins
  a pin ``S`` on the slider (at radius ``e``, assumed) to ``B``: per finger an
  offset slider-crank.  The gripper cable pulls the slider down (away from the
  object) by the *pull* ``p``; that rotates the three fingers inward together
  and compresses the return spring between the slider and the base plate.
* ``p = 0`` is fully open (spring at its open length, 35 mm = free by default);
  ``p = p_max = spring_open_length - spring_closed_length`` (20 mm) is fully
  closed (spring at 15 mm).  The open finger angle is a parameter (assumed);
  the lever length of the default geometry is chosen so that the fingertips meet
  on the axis (aperture ~0) at ``p_max``.

The *aperture* is what ``hedra_msgs/GripperState`` calls it: the distance from
a fingertip to the gripper axis, ``a = r_O + L1 sin(theta)``; it falls
monotonically with the pull.  A measured calibration table (pull -> aperture)
can replace the linkage model; it must be strictly monotonic.

Statics (virtual work, quasi-static, no friction, finger masses neglected):
with a contact force ``F_c`` per finger acting radially on the fingertip and
the spring force ``F_s``, the cable tension holding the gripper still is
``T = F_s(p) + n_fingers * F_c * J(p)`` with ``J = -da/dp > 0``.

Units: SI (m, N, N/m, rad) in and out of every function.
"""

import math
import os

from hedra_common import fields
from hedra_common.safe_yaml import InputError, read_yaml
import numpy as np
from scipy.optimize import brentq

SCHEMA = 'hedra.gripper_geometry/1'
_LENGTH = dict(above=0.0, low=1e-6, high=1.0)  # m
# section -> {field: (required, bounds)}; numbers outside these are not a gripper
_GEOMETRY_FIELDS = {
    'linkage': {
        'finger_length': (True, _LENGTH), 'coupler_length': (True, _LENGTH),
        'ground_link': (True, _LENGTH), 'lever_length': (True, _LENGTH),
        'lever_angle': (True, dict(low=-2 * math.pi, high=2 * math.pi)),
        'slider_pin_radius': (True, dict(low=0.0, high=1.0)),
        'open_finger_angle': (True, dict(low=-math.pi, high=math.pi)),
    },
    'spring': {
        'free_length': (True, _LENGTH), 'closed_length': (True, _LENGTH),
        'open_length': (False, _LENGTH), 'rate': (True, dict(above=0.0, high=1e7)),
    },
    'drive': {
        'spool_radius': (True, _LENGTH),
        'counts_per_rev': (True, dict(above=0.0, high=1e9)),
        'supply_voltage': (True, dict(above=0.0, high=1e3)),
        'winding_resistance': (True, dict(above=0.0, high=1e6)),
        'back_emf_constant': (True, dict(above=0.0, high=1e3)),
        'gear_efficiency': (True, dict(above=0.0, high=1.0)),
        'time_constant': (True, dict(above=0.0, high=100.0)),
        'free_current': (False, dict(low=0.0, high=100.0)),
    },
}
_TOP_FIELDS = ('schema', 'name', 'mass', 'fingers', 'linkage', 'spring', 'calibration_table',
               'drive')


class GripperGeometryError(InputError):
    """An invalid gripper geometry: ``FILE: FIELD: REASON`` (a :class:`ValueError`)."""


class GripperLimitError(ValueError):
    """A pull or aperture outside the gripper's travel (fully open ... fully closed)."""


def default_geometry_path():
    """
    Return the path of the default geometry ``config/gripper.yaml``.

    The source tree's copy (beside this package) when running from the source tree,
    else the installed copy (``share/hedra_gripper/config``, found through the ament
    index or the install prefix).
    """
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.path.join(here, '..', 'config', 'gripper.yaml')]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(os.path.join(prefix, 'share', 'hedra_gripper', 'config',
                                           'gripper.yaml'))
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(
            get_package_share_directory('hedra_gripper'), 'config', 'gripper.yaml'))
    except Exception:  # noqa: B902 - ament index absent or package not installed
        pass
    for path in candidates:
        if os.path.isfile(path):
            return os.path.normpath(path)
    raise FileNotFoundError('hedra_gripper geometry gripper.yaml not found in '
                            + ', '.join(candidates))


def load_geometry(path=None):
    """
    Load and check a gripper geometry YAML into a dict (see ``config/gripper.yaml``).

    :raises GripperGeometryError: ``FILE: FIELD: REASON`` for the first bad field (also when
        the numbers are each in range but make no gripper, e.g. a coupler that cannot reach)
    """
    path = path or default_geometry_path()
    try:
        geometry = read_yaml(path)
        check_geometry(geometry)
        GripperModel(geometry)
    except InputError as exc:
        raise exc.located(path, GripperGeometryError) from None
    except ValueError as exc:
        raise GripperGeometryError('(model)', str(exc), path) from None
    return geometry


def check_geometry(geometry):
    """
    Check the fields of a gripper geometry dict: known keys, finite numbers in range.

    :raises InputError: naming the field
    """
    fields.mapping(geometry, '(top level)')
    fields.check_keys(geometry, _TOP_FIELDS)
    if 'schema' in geometry:
        fields.choice(geometry['schema'], 'schema', (SCHEMA,))
    if 'name' in geometry:
        fields.text(geometry['name'], 'name')
    fields.number(geometry.get('mass', 0.0), 'mass', 0.0, 100.0)
    fields.number(geometry.get('fingers', 3), 'fingers', 1, 12, integer=True)
    for section, spec in _GEOMETRY_FIELDS.items():
        if section == 'drive' and section not in geometry:
            continue  # only the mock plant needs the drive train
        values = fields.mapping(geometry.get(section), section)
        fields.check_keys(values, spec, section)
        for name, (required, bounds) in spec.items():
            if name in values:
                fields.number(values[name], fields.join(section, name), **bounds)
            elif required:
                raise InputError(fields.join(section, name), 'missing')
    table = geometry.get('calibration_table')
    if table is not None:
        fields.mapping(table, 'calibration_table')
        fields.check_keys(table, ('pull', 'aperture'), 'calibration_table')
        for name in ('pull', 'aperture'):
            column = table.get(name)
            if not isinstance(column, list) or not 2 <= len(column) <= 10_000:
                raise InputError(f'calibration_table.{name}', 'expected a list of 2 ... '
                                 f'10000 numbers, got {fields.describe(column)}')
            for i, value in enumerate(column):
                fields.number(value, f'calibration_table.{name}[{i}]', 0.0, 1.0)


class Spring:
    """Linear compression spring between the slider and the base plate."""

    def __init__(self, free_length, closed_length, open_length, rate):
        """Build from lengths in m and the rate in N/m."""
        if not (0.0 < closed_length < open_length <= free_length):
            raise ValueError('spring lengths must satisfy 0 < closed < open <= free, got '
                             f'closed={closed_length} open={open_length} free={free_length}')
        if rate <= 0.0:
            raise ValueError(f'spring rate must be positive, got {rate}')
        self.free_length = float(free_length)
        self.closed_length = float(closed_length)
        self.open_length = float(open_length)
        self.rate = float(rate)

    @property
    def max_pull(self):
        """Slider travel from fully open to fully closed, m (rounded to 1e-12 m)."""
        return round(self.open_length - self.closed_length, 12)

    def length(self, pull):
        """Spring length at a pull, m."""
        return self.open_length - pull

    def force(self, pull):
        """Spring return force at a pull, N (>= 0)."""
        return self.rate * max(0.0, self.free_length - self.length(pull))


class _ApertureModel:
    """Common interface of the linkage model and the calibration table."""

    max_pull = 0.0

    def aperture(self, pull):  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def open_aperture(self):
        """Aperture at pull 0 (fully open), m."""
        return self.aperture(0.0)

    @property
    def closed_aperture(self):
        """Aperture at the maximum pull (fully closed), m."""
        return self.aperture(self.max_pull)

    def check_pull(self, pull):
        """Raise GripperLimitError unless 0 <= pull <= max_pull (1e-9 m slack)."""
        if not math.isfinite(pull) or pull < -1e-9 or pull > self.max_pull + 1e-9:
            raise GripperLimitError(
                f'pull {pull!r} m outside the travel 0 (fully open) ... '
                f'{self.max_pull:.6f} m (fully closed)')
        return min(max(pull, 0.0), self.max_pull)

    def check_aperture(self, aperture):
        """Raise GripperLimitError unless closed <= aperture <= open (1e-9 m slack)."""
        lo, hi = self.closed_aperture, self.open_aperture
        if not math.isfinite(aperture) or aperture < lo - 1e-9 or aperture > hi + 1e-9:
            raise GripperLimitError(
                f'aperture {aperture!r} m outside {lo:.6f} m (fully closed) ... '
                f'{hi:.6f} m (fully open)')
        return min(max(aperture, lo), hi)

    def clamp_aperture(self, aperture):
        """Clamp an aperture into [closed, open]."""
        return min(max(aperture, self.closed_aperture), self.open_aperture)

    def pull(self, aperture):
        """Return the pull giving an aperture (bracketed root finding)."""
        aperture = self.check_aperture(aperture)
        if aperture >= self.open_aperture:
            return 0.0
        if aperture <= self.closed_aperture:
            return self.max_pull
        return brentq(lambda p: self.aperture(p) - aperture, 0.0, self.max_pull,
                      xtol=1e-12, rtol=1e-12, maxiter=200)

    def jacobian(self, pull):
        """Return ``-da/dp`` (> 0): fingertip radial motion per unit of cable pull."""
        pull = self.check_pull(pull)
        h = 1e-6
        lo, hi = max(0.0, pull - h), min(self.max_pull, pull + h)
        return -(self.aperture(hi) - self.aperture(lo)) / (hi - lo)


class LinkageModel(_ApertureModel):
    """The assumed offset slider-crank per finger (module docstring)."""

    def __init__(self, finger_length, coupler_length, ground_link, lever_length,
                 lever_angle, slider_pin_radius, open_finger_angle, max_pull):
        """Build from the geometry's ``linkage`` section (m, rad) and the spring travel (m)."""
        for name, value in (('finger_length', finger_length),
                            ('coupler_length', coupler_length),
                            ('ground_link', ground_link), ('lever_length', lever_length),
                            ('max_pull', max_pull)):
            if not value > 0.0:
                raise ValueError(f'linkage {name} must be positive, got {value}')
        self.finger_length = float(finger_length)
        self.coupler_length = float(coupler_length)
        self.ground_link = float(ground_link)
        self.pivot_radius = self.ground_link / math.sqrt(3.0)
        self.lever_length = float(lever_length)
        self.lever_angle = float(lever_angle)
        self.slider_pin_radius = float(slider_pin_radius)
        self.open_finger_angle = float(open_finger_angle)
        self.max_pull = float(max_pull)
        self._z0 = self._slider_z(self.open_finger_angle)
        # Finger angle at full pull: p(theta) must fall monotonically from theta_open.
        lo = self.open_finger_angle - math.pi / 2
        grid = np.linspace(self.open_finger_angle, lo, 2001)
        pulls = []
        for theta in grid:
            try:
                pulls.append(self._pull_of_angle(theta))
            except ValueError:
                break
            if pulls[-1] >= self.max_pull:
                break
        pulls = np.asarray(pulls)
        if len(pulls) < 2 or pulls[-1] < self.max_pull:
            raise ValueError('linkage cannot reach the full pull of '
                             f'{self.max_pull} m (coupler does not close)')
        if np.any(np.diff(pulls) <= 0.0):
            raise ValueError('linkage passes a toggle point between open and closed: '
                             'pull is not monotonic in the finger angle')
        self.closed_finger_angle = brentq(
            lambda t: self._pull_of_angle(t) - self.max_pull,
            grid[len(pulls) - 1], self.open_finger_angle, xtol=1e-13)

    def _slider_z(self, theta):
        u = theta + self.lever_angle
        bx = self.pivot_radius + self.lever_length * math.sin(u)
        bz = self.lever_length * math.cos(u)
        dx = bx - self.slider_pin_radius
        rad = self.coupler_length ** 2 - dx * dx
        if rad < 0.0:
            raise ValueError(f'coupler cannot reach the finger lever at angle {theta} rad')
        return bz - math.sqrt(rad)

    def _pull_of_angle(self, theta):
        return self._z0 - self._slider_z(theta)

    def finger_angle(self, pull):
        """Finger angle from +z (rad, positive outward) at a pull."""
        pull = self.check_pull(pull)
        if pull <= 0.0:
            return self.open_finger_angle
        if pull >= self.max_pull:
            return self.closed_finger_angle
        return brentq(lambda t: self._pull_of_angle(t) - pull, self.closed_finger_angle,
                      self.open_finger_angle, xtol=1e-14, rtol=1e-14, maxiter=200)

    def aperture(self, pull):
        """Fingertip distance from the gripper axis at a pull, m."""
        return self.pivot_radius + self.finger_length * math.sin(self.finger_angle(pull))

    def jacobian(self, pull):
        """Return ``-da/dp`` (> 0), analytically from the loop-closure derivative."""
        theta = self.finger_angle(pull)
        h = 1e-7
        dp_dtheta = (self._pull_of_angle(theta + h) - self._pull_of_angle(theta - h)) / (2 * h)
        da_dtheta = self.finger_length * math.cos(theta)
        return -da_dtheta / dp_dtheta


class TableModel(_ApertureModel):
    """A measured calibration table: pull (m) -> aperture (m), linearly interpolated."""

    def __init__(self, pulls, apertures):
        """Build from pulls starting at 0 (strictly increasing) and falling apertures."""
        p = np.asarray(pulls, dtype=float)
        a = np.asarray(apertures, dtype=float)
        if p.ndim != 1 or p.shape != a.shape or len(p) < 2:
            raise ValueError('calibration table needs two equal-length lists of >= 2 values')
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(a))):
            raise ValueError('calibration table holds NaN or inf')
        if abs(p[0]) > 1e-12:
            raise ValueError(f'calibration table must start at pull 0 (fully open), got {p[0]}')
        if np.any(np.diff(p) <= 0.0):
            raise ValueError('calibration table pulls must be strictly increasing')
        if np.any(np.diff(a) >= 0.0):
            raise ValueError('calibration table apertures must be strictly decreasing '
                             '(more pull closes the jaws)')
        self._p, self._a = p, a
        self.max_pull = float(p[-1])

    def aperture(self, pull):
        """Interpolated aperture at a pull, m."""
        return float(np.interp(self.check_pull(pull), self._p, self._a))

    def pull(self, aperture):
        """Interpolated pull for an aperture (exact inverse of the interpolant)."""
        aperture = self.check_aperture(aperture)
        return float(np.interp(aperture, self._a[::-1], self._p[::-1]))


class GripperModel:
    """Aperture model + spring + statics of one gripper, built from a geometry dict."""

    def __init__(self, geometry):
        """Build from a geometry dict as ``load_geometry`` returns it."""
        sp = geometry['spring']
        self.spring = Spring(sp['free_length'], sp['closed_length'],
                             sp.get('open_length', sp['free_length']), sp['rate'])
        self.n_fingers = int(geometry.get('fingers', 3))
        self.mass = float(geometry.get('mass', 0.0))
        table = geometry.get('calibration_table')
        if table:
            self.aperture_model = TableModel(table['pull'], table['aperture'])
            if abs(self.aperture_model.max_pull - self.spring.max_pull) > 1e-6:
                raise ValueError('calibration table must span the spring travel '
                                 f'{self.spring.max_pull} m, ends at '
                                 f'{self.aperture_model.max_pull}')
        else:
            lk = geometry['linkage']
            self.aperture_model = LinkageModel(
                lk['finger_length'], lk['coupler_length'], lk['ground_link'],
                lk['lever_length'], lk['lever_angle'], lk['slider_pin_radius'],
                lk['open_finger_angle'], self.spring.max_pull)

    @classmethod
    def from_yaml(cls, path=None):
        """Build from a geometry YAML (default: the package's config/gripper.yaml)."""
        return cls(load_geometry(path))

    @property
    def max_pull(self):
        """Cable pull from fully open to fully closed, m."""
        return self.aperture_model.max_pull

    @property
    def open_aperture(self):
        """Aperture fully open, m."""
        return self.aperture_model.open_aperture

    @property
    def closed_aperture(self):
        """Aperture fully closed, m."""
        return self.aperture_model.closed_aperture

    def aperture(self, pull):
        """Aperture (m) at a cable pull (m); GripperLimitError outside the travel."""
        return self.aperture_model.aperture(pull)

    def pull(self, aperture):
        """Invert aperture(): cable pull in m for an aperture in m (limits checked)."""
        return self.aperture_model.pull(aperture)

    def clamp_aperture(self, aperture):
        """Clamp an aperture into [fully closed, fully open]."""
        return self.aperture_model.clamp_aperture(aperture)

    def jacobian(self, pull):
        """Return ``-da/dp`` at a pull (dimensionless, > 0)."""
        return self.aperture_model.jacobian(pull)

    def spring_length(self, pull):
        """Spring length at a pull, m."""
        self.aperture_model.check_pull(pull)
        return self.spring.length(pull)

    def spring_force(self, pull):
        """Spring return force at a pull, N."""
        return self.spring.force(self.aperture_model.check_pull(pull))

    def holding_tension(self, aperture, contact_force=0.0):
        """
        Cable tension (N) that holds an aperture against the spring and a contact.

        :param aperture: fingertip distance from the axis, m
        :param contact_force: radial force an object exerts on each fingertip, N (>= 0)
        """
        if contact_force < 0.0:
            raise ValueError(f'contact force must be >= 0, got {contact_force}')
        pull = self.pull(aperture)
        return self.spring_force(pull) + self.n_fingers * contact_force * self.jacobian(pull)

    def contact_force(self, aperture, tension):
        """
        Radial force per fingertip (N) that a cable tension exerts at an aperture.

        The inverse of ``holding_tension``: what the fingers squeeze an object with;
        0 when the tension does not exceed the spring force.
        """
        pull = self.pull(aperture)
        excess = tension - self.spring_force(pull)
        return max(0.0, excess) / (self.n_fingers * self.jacobian(pull))
