"""
Grasp state machine of the three-jaw gripper (plain Python, no rclpy).

Time-stepped and pure: feed a ``Measurement`` (time, aperture, cable tension,
driver health) to ``GraspBehaviour.update`` and get back the aperture to command,
the state, feedback and, once a goal ends, its ``GraspResult``.  Goals come in
through ``start`` (a new goal preempts the old one, which ends ABORTED) and
``cancel`` (stops where the jaws are).

Conventions follow ros2_control's gripper_action_controller:

* ``goal_tolerance``: the goal is reached when ``|aperture - goal| <= tolerance``;
* stall: the aperture speed stays below ``stall_velocity_threshold`` while the load
  is high for ``stall_timeout`` seconds.  "Load is high" means the measured
  tension exceeds the tension the model needs to close the empty gripper at that
  aperture (the spring) by ``stall_effort_threshold``, or reaches
  ``stall_effort_fraction`` of the goal's ``max_effort`` (the current limit);
* ``allow_stalling``: a stall ends the goal SUCCEEDED with ``stalled`` true (an
  object is grasped); otherwise ABORTED.

While closing, the command leads the measured aperture by ``closing_lead``
(never past the goal), plus up to another ``closing_lead`` while the jaws move
(speed x ``LEAD_HORIZON`` for the feedback delay), so that a blocked finger never
leaves the motor's position loop with a large error (the board would latch a STALL fault
after 500 ms of saturated output).  That speed term is for free motion only: it is dropped
once a sample's tension reaches half the force limit below, since a speed lead carried into
the contact with a soft object is squeezed into it (at ``max_effort`` 4 N the soft ball took
9.4 N of tension against the board's 5 N current limit; the limiter cut the duty to ~0, the
loaded jaws back-drove the motor with a current still above the limit, and OVERCURRENT
latched after 100 ms).  At a stall the board's position loop turns
that lead into motor current (tension ~ lead), so the lead is the force command:
whenever a new sample's tension is above ``stall_effort_fraction`` of
``max_effort`` the lead is scaled down by limit / tension (and recovers at
``LEAD_RECOVERY`` per second below it).  The jaws then stop advancing at about
that tension instead of crushing the object up to the board's current limit (while
force-limited the lead is taken from the innermost aperture seen, not from the
measurement, or a soft object would push the jaws open and never stall); a goal
whose lead had to be scaled counts as loaded for the stall check.

After a stall the command stays where the closing left it (never more than
``hold_squeeze`` inside the stall aperture), and while it holds an object a slow
integral force loop keeps the low-passed tension between
``hold_release_fraction`` x ``max_effort`` and ``max_effort``: outside that band
the command moves at ``hold_gain`` x (the tension's distance from the band's
middle), at most ``hold_backoff_speed``, and stops once the tension is back in
it.  The gain is low on purpose: a board current limiter may toggle tick by tick
(so single samples alias) and the samples arrive late on a loaded host; a fast
bang-bang loop limit-cycles around the limit.
``max_effort`` is respected by the behaviour itself; the board's current limit
(sent with a margin above it) is only a backstop that is never reached at rest.

States are numbered as ``hedra_msgs/GripperState.STATE_*``.
"""

from dataclasses import dataclass
import math

# Per second: how fast the closing lead's force scale recovers toward 1 while the
# tension is below the limit (the board's current limiter recovers at 2 /s too).
LEAD_RECOVERY = 2.0
# s: while the jaws close at speed v the lead grows by v x this (at most closing_lead more),
# for the feedback delay of the driver chain; a blocked finger (v ~ 0) gets closing_lead only.
LEAD_HORIZON = 0.1

UNKNOWN = 0
OPEN = 1
CLOSING = 2
HOLDING = 3
STALLED = 4
OPENING = 5
RELEASED = 6
FAULT = 7

STATE_NAMES = {UNKNOWN: 'UNKNOWN', OPEN: 'OPEN', CLOSING: 'CLOSING', HOLDING: 'HOLDING',
               STALLED: 'STALLED', OPENING: 'OPENING', RELEASED: 'RELEASED', FAULT: 'FAULT'}

SUCCEEDED = 'succeeded'
ABORTED = 'aborted'
CANCELED = 'canceled'


@dataclass
class BehaviourConfig:
    """Tuning of the grasp behaviour (SI units)."""

    goal_tolerance: float = 0.002            # m
    stall_velocity_threshold: float = 0.005  # m/s of aperture
    stall_timeout: float = 0.25              # s
    stall_effort_threshold: float = 2.0      # N of tension above the empty-gripper tension
    stall_effort_fraction: float = 0.9       # of max_effort
    allow_stalling: bool = True
    closing_lead: float = 0.0015             # m of aperture ahead of the measurement
    hold_squeeze: float = 0.0015             # m of aperture inside the stall point
    hold_backoff_speed: float = 0.01         # m/s of aperture while over max_effort
    hold_release_fraction: float = 0.8       # of max_effort: below it, squeeze again
    hold_gain: float = 3.0e-4                # m/s of aperture per N, hold force loop
    effort_time_constant: float = 0.05       # s, low-pass of the tension while holding
    goal_timeout: float = 10.0               # s
    velocity_time_constant: float = 0.03     # s, low-pass of the aperture speed
    open_aperture: float = 0.045             # m, fully open (from the model)
    closed_aperture: float = 0.0             # m, fully closed (from the model)

    def validate(self):
        """Raise ValueError on a negative or inconsistent setting."""
        for name in ('goal_tolerance', 'stall_velocity_threshold', 'stall_timeout',
                     'stall_effort_threshold', 'closing_lead', 'hold_squeeze',
                     'hold_backoff_speed', 'hold_gain', 'effort_time_constant',
                     'goal_timeout', 'velocity_time_constant'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value}')
        if not 0.0 < self.stall_effort_fraction <= 1.0:
            raise ValueError('stall_effort_fraction must be in (0, 1]')
        if not 0.0 <= self.hold_release_fraction < 1.0:
            raise ValueError('hold_release_fraction must be in [0, 1)')
        if not self.closed_aperture < self.open_aperture:
            raise ValueError('closed_aperture must be below open_aperture')


@dataclass
class Measurement:
    """One sample of the gripper as the driver reports it."""

    t: float                 # s, monotonic time of the sample
    aperture: float          # m (may be NaN when not ok: no data)
    effort: float            # N, cable tension (may be NaN when not ok)
    ok: bool = True          # driver enabled, no fault, data fresh
    reason: str = ''         # why not ok
    age: float = 0.0         # s the sample is old when the command is computed


@dataclass
class GraspResult:
    """How a goal ended (fields of hedra_msgs/action/Grasp's result + the outcome)."""

    outcome: str             # SUCCEEDED, ABORTED or CANCELED
    position: float
    effort: float
    stalled: bool
    reached_goal: bool
    message: str = ''


@dataclass
class Output:
    """What one update step asks for."""

    state: int
    command: float           # aperture to command, m; NaN = send nothing
    position: float
    effort: float
    stalled: bool
    reached_goal: bool
    object_detected: bool
    result: GraspResult = None

    @property
    def state_name(self):
        """Name of the state, for humans."""
        return STATE_NAMES[self.state]


class GraspBehaviour:
    """The grasp state machine (module docstring)."""

    def __init__(self, config=None, free_tension=None):
        """Build from a config and a function aperture -> empty-gripper tension (N)."""
        self.config = config or BehaviourConfig()
        self.config.validate()
        self._free_tension = free_tension or (lambda aperture: 0.0)
        self.state = UNKNOWN
        self._goal = None           # (target, max_effort, closing, t_start)
        self._command = math.nan
        self._had_object = False
        self._last = None
        self._dt = 0.0
        self._velocity = 0.0
        self._stall_since = None
        self._stalled = False
        self._reached = False
        self._hold = None           # (squeeze command, max_effort) while holding an object
        self._effort = 0.0          # low-passed tension
        self._lead_scale = 1.0      # force scale of the closing lead (module docstring)
        self._anchor = None         # innermost aperture while force-limited (this goal)

    # -- goals -----------------------------------------------------------------------
    @property
    def active(self):
        """Tell whether a goal runs."""
        return self._goal is not None

    def start(self, t, target, max_effort):
        """
        Start a goal: close or open to ``target`` (m, clamped) with ``max_effort`` N.

        Returns the preempted goal's result (ABORTED) or None.
        """
        if not (math.isfinite(target) and math.isfinite(max_effort) and max_effort > 0.0):
            raise ValueError(f'invalid goal: position {target}, max_effort {max_effort}')
        previous = None
        if self._goal is not None:
            previous = self._finish(ABORTED, 'preempted by a new goal')
        cfg = self.config
        target = min(max(target, cfg.closed_aperture), cfg.open_aperture)
        aperture = self._last.aperture if self._last else cfg.open_aperture
        self._goal = (target, float(max_effort), target < aperture, t)
        self._hold = None
        self._stall_since = None
        self._stalled = False
        self._reached = False
        self._lead_scale = 1.0
        self._anchor = None
        return previous

    def cancel(self, t):
        """Cancel the active goal: the jaws stop where they are.  Returns its result."""
        if self._goal is None:
            return None
        if self._last is not None:
            self._command = self._last.aperture
        result = self._finish(CANCELED, 'canceled')
        self.state = self._idle_state()
        return result

    # -- stepping --------------------------------------------------------------------
    def update(self, m):
        """Advance with one measurement; return an ``Output``."""
        result = None
        if not m.ok:
            if self._goal is not None:
                result = self._finish(ABORTED, m.reason or 'driver not ready')
            self.state = FAULT if self._last is not None else UNKNOWN
            self._command = math.nan
            self._hold = None  # never re-squeeze by itself after a fault
            return self._output(m, result)
        self._estimate_velocity(m)
        if self.state in (UNKNOWN, FAULT) and self._goal is None:
            self.state = self._idle_state()
        if self._goal is not None:
            result = self._step_goal(m)
        elif self._hold is not None and self.state == STALLED:
            self._step_hold(m)
        return self._output(m, result)

    def _step_hold(self, m):
        """Keep the squeeze on a held object within max_effort (module docstring)."""
        cfg = self.config
        squeeze, max_effort = self._hold
        dt = min(self._dt, 0.1)  # a gap in the data is not a licence to jump
        low = cfg.hold_release_fraction * max_effort
        if low <= self._effort <= max_effort:
            return  # in the band: hold still
        error = self._effort - 0.5 * (low + max_effort)  # outside: head for the middle
        rate = max(-cfg.hold_backoff_speed, min(cfg.hold_backoff_speed, cfg.hold_gain * error))
        self._command = min(max(self._command + rate * dt, squeeze), cfg.open_aperture)

    def _scale_lead(self, m, max_effort):
        """Scale the closing lead down while the tension is above the limit (docstring)."""
        if self._dt <= 0.0:
            return  # not a new sample
        limit = self.config.stall_effort_fraction * max_effort
        if m.effort > limit:
            self._lead_scale *= limit / m.effort
        else:
            self._lead_scale = min(1.0, self._lead_scale + LEAD_RECOVERY * min(self._dt, 0.1))

    def _step_goal(self, m):
        cfg = self.config
        target, max_effort, closing, t0 = self._goal
        if abs(m.aperture - target) <= cfg.goal_tolerance:
            self._reached = True
            self._command = target
            result = self._finish(SUCCEEDED, '')
            if closing or m.aperture < cfg.open_aperture - cfg.goal_tolerance:
                self.state = HOLDING
            else:
                self.state = RELEASED if self._had_object else OPEN
            self._had_object = False
            return result
        if m.t - t0 > cfg.goal_timeout:
            self._command = m.aperture
            result = self._finish(
                ABORTED, f'goal not reached in {cfg.goal_timeout:.1f} s '
                f'(aperture {m.aperture * 1e3:.1f} mm, goal {target * 1e3:.1f} mm)')
            self.state = self._idle_state()
            return result
        if closing:
            self._scale_lead(m, max_effort)
        if closing and self._stall_detected(m, max_effort):
            self._stalled = True
            if cfg.allow_stalling:
                squeeze = max(target, m.aperture - cfg.hold_squeeze)
                previous = self._command if math.isfinite(self._command) else m.aperture
                self._command = min(max(previous, squeeze), cfg.open_aperture)
                self._hold = (squeeze, max_effort)
                self._had_object = True
                result = self._finish(SUCCEEDED, '')
            else:
                self._command = m.aperture
                result = self._finish(
                    ABORTED, f'stalled at {m.aperture * 1e3:.1f} mm before the goal '
                    f'{target * 1e3:.1f} mm and allow_stalling is false')
            self.state = STALLED
            return result
        if closing:
            self.state = CLOSING
            # The lead is meant relative to where the jaws are now, not to where they were
            # when sampled: on a loaded host the samples come late, and a lead on the stale
            # aperture alone lets the approach go stop-and-go at about lead / delay, with
            # stops of near-zero speed and current spikes that look like a stall.
            horizon = min(max(m.age, LEAD_HORIZON), 0.5)
            ahead = min(cfg.closing_lead, max(0.0, -self._velocity * horizon))
            if m.effort >= 0.5 * cfg.stall_effort_fraction * max_effort:
                ahead = 0.0  # in contact: no speed lead (module docstring)
            base = m.aperture - ahead
            if self._lead_scale < 1.0:
                # Force-limited: lead from the innermost aperture seen since the limit was
                # first reached, so that a soft object pushing the jaws back open is not
                # followed outward (that gives way to it and never stalls).
                self._anchor = m.aperture if self._anchor is None else min(self._anchor,
                                                                           m.aperture)
                base = self._anchor
            self._command = max(target, base - self._lead_scale * cfg.closing_lead)
        else:
            self.state = OPENING
            self._command = target
        return None

    def _stall_detected(self, m, max_effort):
        cfg = self.config
        # The spring criterion on the low-passed tension: single samples of a moving motor
        # carry acceleration current spikes of several N.
        loaded = (self._effort - self._free_tension(m.aperture) >= cfg.stall_effort_threshold
                  or m.effort >= cfg.stall_effort_fraction * max_effort
                  or self._lead_scale < 1.0)
        if abs(self._velocity) < cfg.stall_velocity_threshold and loaded:
            if self._stall_since is None:
                self._stall_since = m.t
            return m.t - self._stall_since >= cfg.stall_timeout
        self._stall_since = None
        return False

    def _estimate_velocity(self, m):
        last = self._last
        self._last = m
        self._dt = 0.0
        if last is None or not m.t > last.t:
            self._effort = m.effort if last is None else self._effort
            return
        dt = self._dt = m.t - last.t
        raw = (m.aperture - last.aperture) / dt
        tau = self.config.velocity_time_constant
        alpha = 1.0 if tau <= 0.0 else min(1.0, dt / tau)
        self._velocity += alpha * (raw - self._velocity)
        tau = self.config.effort_time_constant
        alpha = 1.0 if tau <= 0.0 else min(1.0, dt / tau)
        self._effort += alpha * (m.effort - self._effort)

    def _idle_state(self):
        if self._last is None:
            return UNKNOWN
        if self._last.aperture >= self.config.open_aperture - self.config.goal_tolerance:
            return RELEASED if self._had_object else OPEN
        if self._had_object:
            return STALLED
        return HOLDING

    def _finish(self, outcome, message):
        last = self._last
        position = last.aperture if last else math.nan
        effort = last.effort if last else math.nan
        self._goal = None
        return GraspResult(outcome, position, effort, self._stalled, self._reached, message)

    def _output(self, m, result):
        last = self._last or m
        return Output(state=self.state, command=self._command, position=last.aperture,
                      effort=last.effort, stalled=self._stalled, reached_goal=self._reached,
                      object_detected=self.state == STALLED, result=result)

    @property
    def velocity(self):
        """Return the filtered aperture speed, m/s."""
        return self._velocity
