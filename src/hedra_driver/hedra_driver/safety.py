"""
The driver's safety state machine (plain Python): what may move the motors, and when.

States: ``DISCONNECTED`` (no handshaken link), ``IDLE`` (link up, motors off), ``ENABLED``
(motors on), ``FAULT`` (a board fault is latched), ``ESTOP`` (an e-stop is latched).
The state is derived from latches, highest priority first::

    ESTOP         if the e-stop latch is set
    DISCONNECTED  elif the link is down
    FAULT         elif a fault is latched
    ENABLED       elif enabled
    IDLE          otherwise

Events and what they do (any event not listed for a state changes nothing):

================  =================================  ===========================================
event             accepted in                        effect
================  =================================  ===========================================
``connected``     any                                link up; enabled stays off (never straight
                                                     back to ENABLED after a reconnect)
``link_lost``     any                                link down; enabled off; armed off
``board_fault``   any                                fault latch set (reason kept); enabled off
``estop(True)``   any                                e-stop latch and "pressed" set; enabled off
``estop(False)``  any                                "pressed" cleared; the latch stays
``clear_fault``   not while the e-stop is pressed    clears the e-stop latch and the fault
                                                     latch; enabled stays off (-> IDLE or
                                                     DISCONNECTED)
``enable``        IDLE and the node active           enabled on, armed off (-> ENABLED)
``disable``       any                                enabled off, armed off (ENABLED -> IDLE)
``command``       ENABLED                            armed on: motion allowed from now on
``deactivate``    any                                enabled off, armed off, node inactive
``activate``      any                                node active (does not enable)
================  =================================  ===========================================

What clears what: the e-stop latch only ``clear_fault`` with the e-stop released; a fault
latch only ``clear_fault`` (the node also clears the board's faults; a cause still present
re-latches at the next status); DISCONNECTED only a new handshake, which leads to IDLE;
ENABLED only ``enable`` from IDLE.  Motion (sending targets) is allowed only when
:attr:`SafetyMachine.may_move`: state ENABLED *and* a command arrived after enabling.
"""

from dataclasses import dataclass

DISCONNECTED = 'DISCONNECTED'
IDLE = 'IDLE'
ENABLED = 'ENABLED'
FAULT = 'FAULT'
ESTOP = 'ESTOP'
STATES = (DISCONNECTED, IDLE, ENABLED, FAULT, ESTOP)


@dataclass(frozen=True)
class Result:
    """Outcome of an event: accepted or not, the states before and after, and why."""

    accepted: bool
    before: str
    after: str
    message: str = ''


class SafetyMachine:
    """Latches and the derived state; see the module docstring for the table."""

    def __init__(self):
        """Start DISCONNECTED, inactive, nothing latched."""
        self.link_up = False
        self.active = False
        self.enabled = False
        self.armed = False
        self.estop_latched = False
        self.estop_pressed = False
        self.fault_reason = ''

    @property
    def state(self) -> str:
        """Return the derived state."""
        if self.estop_latched:
            return ESTOP
        if not self.link_up:
            return DISCONNECTED
        if self.fault_reason:
            return FAULT
        if self.enabled:
            return ENABLED
        return IDLE

    @property
    def reason(self) -> str:
        """Why the state is ESTOP or FAULT, empty otherwise."""
        state = self.state
        if state == ESTOP:
            return 'e-stop' + (' pressed' if self.estop_pressed else ' latched (released)')
        if state == FAULT:
            return self.fault_reason
        return ''

    @property
    def may_move(self) -> bool:
        """Return True only when enabled and a command arrived after enabling."""
        return self.state == ENABLED and self.armed and self.active

    @property
    def motors_on(self) -> bool:
        """Whether the board's motors should be enabled."""
        return self.state == ENABLED and self.active

    def _result(self, before: str, accepted: bool = True, message: str = '') -> Result:
        return Result(accepted, before, self.state, message)

    def _stop(self) -> None:
        self.enabled = False
        self.armed = False

    def connected(self) -> Result:
        """Handle a successful handshake."""
        before = self.state
        self.link_up = True
        self._stop()
        return self._result(before)

    def link_lost(self, why: str = '') -> Result:
        """Handle the link going down (I/O error, timeouts, board reset)."""
        before = self.state
        self.link_up = False
        self._stop()
        return self._result(before, message=why)

    def board_fault(self, reason: str) -> Result:
        """Latch a fault the board reports (or the node found)."""
        before = self.state
        if not self.fault_reason:
            self.fault_reason = reason or 'board fault'
        self._stop()
        return self._result(before, message=self.fault_reason)

    def estop(self, pressed: bool) -> Result:
        """Handle an e-stop message: True latches, False only releases the button."""
        before = self.state
        if pressed:
            self.estop_latched = True
            self.estop_pressed = True
            self._stop()
        else:
            self.estop_pressed = False
        return self._result(before)

    def clear_fault(self) -> Result:
        """Clear the e-stop and fault latches (refused while the e-stop is pressed)."""
        before = self.state
        if self.estop_pressed:
            return self._result(before, False, 'e-stop still pressed: release it first')
        self.estop_latched = False
        self.fault_reason = ''
        self._stop()
        return self._result(before)

    def enable(self) -> Result:
        """Enable the motors: only from IDLE while the node is active."""
        before = self.state
        if not self.active:
            return self._result(before, False, 'node not active: activate it first')
        if before == ENABLED:
            return self._result(before, True, 'already enabled')
        if before != IDLE:
            why = self.reason or 'no link to the board'
            return self._result(before, False, f'cannot enable in {before}: {why}')
        self.enabled = True
        self.armed = False
        return self._result(before)

    def disable(self) -> Result:
        """Disable the motors."""
        before = self.state
        self._stop()
        return self._result(before)

    def command(self) -> Result:
        """Handle a valid, fresh command: arms motion when ENABLED."""
        before = self.state
        if before != ENABLED:
            return self._result(before, False, f'ignored in {before}')
        self.armed = True
        return self._result(before)

    def activate(self) -> Result:
        """Handle the lifecycle node becoming active."""
        before = self.state
        self.active = True
        return self._result(before)

    def deactivate(self) -> Result:
        """Handle the lifecycle node becoming inactive: motors off."""
        before = self.state
        self.active = False
        self._stop()
        return self._result(before)
