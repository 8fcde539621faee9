"""
The gripper as a plant for the mock board's motor 3 (plain Python, no rclpy).

``GripperPlant.step(dt, duty) -> (position_counts, current_A)`` is the per-motor
plant interface of ``hedra_driver.mock_board``: the board's position loop hands
it a duty in -1 ... 1 and reads back the encoder counts and the motor current.

What it simulates (every constant from the geometry file's ``drive`` section):

* a brushed DC gearmotor at the output shaft: current
  ``I = (duty V - k_e w) / R`` (reported as ``|I| + free_current``, the driver's
  effort model), torque ``eta k_e I``, speed following its
  steady-state value under load with a first-order lag (``time_constant``);
* a spool of radius ``r`` winding the cable: pull ``p = r phi`` (``phi`` the spool
  angle, 0 = fully open with the cable just taut); a negative pull is slack cable;
* the linkage and spring of ``kinematics.GripperModel`` (tabulated, so a step is
  cheap): cable tension ``T = F_spring(p) + n F_contact J(p)`` plus a stiff end
  stop at full pull (the fingertips meet);
* at most one object between the jaws: a sphere of a diameter, a contact
  stiffness (in series with the fingers' own compliance), a mass and a lateral
  offset from the gripper axis.  Each fingertip pushes on it radially; the object
  slides on its support when the net push beats friction ``mu_support m g``.

The cable tension is quasi-static (fingers and slider are light); the motor is the
only dynamic element.  ``step`` integrates in substeps of at most
``max_substep`` seconds so that stiff contacts stay stable.  As in
``hedra_driver.plant.DCMotorPlant``, the 156:1 gearbox holds with the bridge off
(duty 0: the spring does not back-drive it); under a non-zero duty a load larger
than the motor's torque does turn it backwards.

The attributes the mock board reads or scripts are there too: ``position``
(float counts, read at a board reset), ``no_load_speed`` (counts/s, for the
ENCODER fault check), ``stalled`` (jammed shaft), ``driver_fault`` (MC33926 SF)
and ``external_load`` (extra load, fraction of stall torque).
"""

from dataclasses import dataclass, replace
import math

import numpy as np

from hedra_gripper.kinematics import GripperModel, load_geometry

GRAVITY = 9.81


@dataclass
class GraspObject:
    """A sphere placed between the jaws."""

    name: str
    diameter: float          # m
    stiffness: float         # N/m, radial contact stiffness per fingertip
    mass: float              # kg
    friction: float          # fingertip pad / object friction coefficient
    offset: tuple = (0.0, 0.0)   # m, centre offset from the gripper axis (x, y)
    mu_support: float = 0.5  # friction against whatever it rests on

    @property
    def radius(self):
        """Sphere radius, m."""
        return 0.5 * self.diameter


# The paper's test objects; sizes and stiffnesses are assumptions (the paper gives masses).
PRESETS = {
    'nothing': None,
    'ball': GraspObject('ball', diameter=0.060, stiffness=500.0, mass=0.024, friction=0.8),
    'toy': GraspObject('toy', diameter=0.050, stiffness=2.0e4, mass=0.097, friction=0.4),
}


def make_object(name, diameter=None, offset=(0.0, 0.0)):
    """Return a copy of a preset object ('ball', 'toy', 'nothing') with changes."""
    if name not in PRESETS:
        raise ValueError(f'unknown object {name!r}; presets: {sorted(PRESETS)}')
    base = PRESETS[name]
    if base is None:
        return None
    return replace(base, diameter=diameter or base.diameter, offset=tuple(offset))


class GripperPlant:
    """Motor + spool + linkage + spring + object: ``step(dt, duty) -> (counts, amps)``."""

    max_substep = 2.5e-4       # s
    finger_stiffness = 5.0e3   # N/m, fingertip compliance (printed fingers), in series
    stop_stiffness = 2.0e5     # N/m at the cable, end stop beyond full pull
    table_points = 2001

    def __init__(self, geometry=None, obj=None, model=None):
        """Build from a geometry dict (default geometry if None) and an optional object."""
        geometry = geometry or load_geometry()
        self.model = model or GripperModel(geometry)
        drive = geometry['drive']
        self.spool_radius = float(drive['spool_radius'])
        self.counts_per_rev = float(drive['counts_per_rev'])
        self.voltage = float(drive['supply_voltage'])
        self.resistance = float(drive['winding_resistance'])
        self.k_e = float(drive['back_emf_constant'])
        self.efficiency = float(drive['gear_efficiency'])
        self.time_constant = float(drive['time_constant'])
        self.free_current = float(drive.get('free_current', 0.0))
        self._pulls = np.linspace(0.0, self.model.max_pull, self.table_points)
        self._apertures = np.array([self.model.aperture(p) for p in self._pulls])
        self._jacobians = np.array([self.model.jacobian(p) for p in self._pulls])
        self._fingers = [(math.cos(a), math.sin(a))
                         for a in (2.0 * math.pi * i / self.model.n_fingers
                                   for i in range(self.model.n_fingers))]
        self.obj = None
        self.reset()
        self.place(obj)

    # -- set-up ------------------------------------------------------------------------
    def reset(self):
        """Set the initial state: spool at 0 (fully open, cable just taut), motor at rest."""
        self.stalled = False
        self.driver_fault = False
        self.external_load = 0.0
        self.angle = 0.0
        self.speed = 0.0
        self.current = 0.0
        self.tension = 0.0
        self.contact_forces = [0.0] * self.model.n_fingers

    def place(self, obj):
        """Put an object (``GraspObject`` or preset name) between the jaws, or None."""
        if isinstance(obj, str):
            obj = make_object(obj)
        self.obj = obj
        self._centre = list(obj.offset) if obj else [0.0, 0.0]
        self.tension = self._tension(self.pull)

    def remove_object(self):
        """Take the object away (it was lifted out, or it fell)."""
        self.place(None)

    # -- readings ----------------------------------------------------------------------
    @property
    def counts_per_metre(self):
        """Return the encoder counts per metre of cable pull."""
        return self.counts_per_rev / (2.0 * math.pi * self.spool_radius)

    @property
    def no_load_speed(self):
        """Return the motor's no-load speed at full duty, counts/s."""
        return self.voltage / self.k_e * self.counts_per_rev / (2.0 * math.pi)

    @property
    def position(self):
        """Return the encoder position as a float, counts (what the board floors)."""
        return self.angle * self.counts_per_rev / (2.0 * math.pi)

    @property
    def position_counts(self):
        """Return the encoder position, counts (positive = cable wound in = closing)."""
        return int(math.floor(self.angle * self.counts_per_rev / (2.0 * math.pi) + 0.5))

    @property
    def pull(self):
        """Cable pull at the slider, m (0 when the cable is slack)."""
        return max(0.0, self.spool_radius * self.angle)

    @property
    def aperture(self):
        """Fingertip distance from the axis, m."""
        return float(np.interp(self.pull, self._pulls, self._apertures))

    @property
    def object_centre(self):
        """Object centre (x, y) in m, or None without an object."""
        return tuple(self._centre) if self.obj else None

    def grip_force(self):
        """Sum of the fingertip normal forces on the object, N."""
        return sum(self.contact_forces)

    def can_lift(self):
        """Tell whether friction at the fingertips carries the object's weight."""
        return bool(self.obj) and (self.obj.friction * self.grip_force()
                                   >= self.obj.mass * GRAVITY)

    # -- physics -----------------------------------------------------------------------
    def _contacts(self, aperture, move_object):
        """Per-finger radial contact force (N) at an aperture; may slide the object."""
        obj = self.obj
        n = len(self._fingers)
        if obj is None:
            return [0.0] * n
        k = 1.0 / (1.0 / obj.stiffness + 1.0 / self.finger_stiffness)
        cx, cy = self._centre
        forces, fx, fy = [], 0.0, 0.0
        for ux, uy in self._fingers:
            # Fingertip on the ray through u at radius `aperture`; the object's surface
            # on that ray (its far side from the axis) is at c.u + sqrt(R^2 - (c x u)^2).
            along = cx * ux + cy * uy
            across = cx * uy - cy * ux
            if abs(across) >= obj.radius:
                forces.append(0.0)
                continue
            surface = along + math.sqrt(obj.radius ** 2 - across ** 2)
            force = k * max(0.0, surface - aperture)
            forces.append(force)
            fx -= force * ux
            fy -= force * uy
        if move_object:
            push = math.hypot(fx, fy)
            hold = obj.mu_support * obj.mass * GRAVITY
            if push > hold:
                # Quasi-static slide: the object yields until the push drops to friction.
                step = (push - hold) / (push * 2.0 * k)
                self._centre = [cx + fx * step, cy + fy * step]
        return forces

    def _tension(self, pull, move_object=False):
        if self.spool_radius * self.angle <= 0.0:
            self.contact_forces = self._contacts(self._apertures[0], move_object)
            return 0.0
        p = min(pull, self.model.max_pull)
        aperture = float(np.interp(p, self._pulls, self._apertures))
        jac = float(np.interp(p, self._pulls, self._jacobians))
        self.contact_forces = self._contacts(aperture, move_object)
        tension = self.model.spring.force(p) + sum(self.contact_forces) * jac
        if pull > self.model.max_pull:
            tension += self.stop_stiffness * (pull - self.model.max_pull)
        return tension

    def step(self, dt, duty):
        """Advance ``dt`` seconds at PWM ``duty`` (-1 ... 1); return (counts, amps)."""
        if not (dt >= 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be finite and >= 0, got {dt}')
        duty = min(1.0, max(-1.0, float(duty))) if math.isfinite(duty) else 0.0
        if self.driver_fault:
            duty = 0.0  # the bridge is off while SF is asserted
        n = max(1, int(math.ceil(dt / self.max_substep)))
        h = dt / n
        r, ke, res = self.spool_radius, self.k_e, self.resistance
        stall_torque = self.efficiency * ke * self.voltage / res
        alpha = min(1.0, h / self.time_constant) if self.time_constant > 0 else 1.0
        for _ in range(n):
            self.tension = self._tension(self.pull, move_object=True)
            if self.stalled:
                self.speed = 0.0
            elif duty == 0.0:
                self.speed -= alpha * self.speed  # the gearbox holds: no back-driving
            else:
                load = self.tension * r + self.external_load * stall_torque
                steady = (duty * self.voltage - load * res / (self.efficiency * ke)) / ke
                self.speed += alpha * (steady - self.speed)
            self.angle += self.speed * h
            self.current = (duty * self.voltage - ke * self.speed) / res if duty else 0.0
        self.tension = self._tension(self.pull)
        return self.position, self.measured_current()

    def measured_current(self):
        """Return what the MC33926 FB pin reports: |torque current| + free current, A."""
        moving = self.current != 0.0 or abs(self.speed) > 1e-3
        return abs(self.current) + (self.free_current if moving else 0.0)

    def tension_per_amp(self):
        """Cable tension per amp of motor current at stall (the drive's constant), N/A."""
        return self.efficiency * self.k_e / self.spool_radius
