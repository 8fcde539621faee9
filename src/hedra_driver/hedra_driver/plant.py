"""
Motor plant models the mock board drives: one object per motor.

A plant is anything with ``step(dt, duty) -> (position_counts, current_A)``: the board calls
it once per loop period with the H-bridge duty in -1 ... 1 (0 while the motor is disabled)
and gets back the encoder position (counts, float; the board truncates it to an integer
counter) and the motor current (A, what the MC33926 FB pin reports).  Optional attributes
the board reads when present:

- ``driver_fault`` (bool): the MC33926 status flag SF is asserted (latches ``DRIVER``).

Plants plug into :class:`hedra_driver.mock_board.MockBoard` via ``plants=[...]``:
a gripper plant (spring, linkage, objects between the jaws) subclasses :class:`DCMotorPlant`
and overrides :meth:`DCMotorPlant.load` (fraction of stall torque the mechanism opposes);
a physics-backed plant implements ``step`` itself (e.g. it sets a motor torque in MuJoCo and
returns the wound cable converted to counts).
"""

import math
from typing import Protocol, Tuple


class MotorPlant(Protocol):
    """What the board needs from a motor."""

    def step(self, dt: float, duty: float) -> Tuple[float, float]:
        """Advance ``dt`` seconds at ``duty``; return (position in counts, current in A)."""


class DCMotorPlant:
    """
    Brushed DC gearmotor with encoder, in encoder counts (Pololu 20D 156:1 by default).

    Speed has first-order dynamics toward ``duty · no_load_speed`` reduced by the load:
    ``dω/dt = (no_load_speed · (duty − load) − ω) / tau`` (``load`` signed, in fractions of
    stall torque, opposing positive motion when positive; with the bridge off, duty 0, the
    156:1 gearbox holds and the target speed is 0).  The current follows the torque
    the motor makes: ``i = i_free + i_stall · |duty − ω / no_load_speed|``, so it rises with
    load and reaches ``i_stall`` at full duty against a blocked shaft.  ``stalled = True``
    blocks the shaft (a jammed mechanism): ω = 0.
    """

    def __init__(self, no_load_speed: float = 3500.0, tau: float = 0.02,
                 stall_current: float = 1.6, free_current: float = 0.05,
                 position: float = 0.0):
        """Create a motor at rest at ``position`` counts (speeds in counts/s, currents A)."""
        self.no_load_speed = float(no_load_speed)
        self.tau = float(tau)
        self.stall_current = float(stall_current)
        self.free_current = float(free_current)
        self.position = float(position)
        self.speed = 0.0
        self.current = 0.0
        self.stalled = False
        self.driver_fault = False
        self.external_load = 0.0  # constant extra load, fraction of stall torque

    def load(self, position: float, speed: float) -> float:
        """Load torque as a fraction of stall torque (override for a mechanism)."""
        return self.external_load

    def step(self, dt: float, duty: float) -> Tuple[float, float]:
        """Advance ``dt`` s at ``duty``; return (position counts, current A)."""
        duty = max(-1.0, min(1.0, float(duty))) if math.isfinite(duty) else 0.0
        if self.driver_fault:
            duty = 0.0  # the bridge is off while SF is asserted
        if self.stalled:
            self.speed = 0.0
            torque = abs(duty)
        else:
            load = self.load(self.position, self.speed)
            # 156:1 is not backdrivable: with the bridge off the load does not turn it.
            target = self.no_load_speed * (duty - load) if duty else 0.0
            alpha = 1.0 - math.exp(-dt / self.tau) if self.tau > 0 else 1.0
            self.speed += (target - self.speed) * alpha
            self.position += self.speed * dt
            torque = abs(duty - self.speed / self.no_load_speed) if duty else 0.0
        moving = duty != 0.0 or abs(self.speed) > 1.0
        self.current = (self.free_current if moving else 0.0) + self.stall_current * torque
        return self.position, self.current


class SpringLoadedPlant(DCMotorPlant):
    """DC motor working against a linear spring (a simple gripper-like mechanism)."""

    def __init__(self, stiffness: float = 1e-4, rest: float = 0.0, **kwargs):
        """Create it; ``stiffness`` is the load fraction per count from ``rest``."""
        super().__init__(**kwargs)
        self.stiffness = float(stiffness)
        self.rest = float(rest)

    def load(self, position: float, speed: float) -> float:
        """Spring load plus the constant external load."""
        return self.stiffness * (position - self.rest) + self.external_load
