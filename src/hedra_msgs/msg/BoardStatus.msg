# Health of the motor board and of the serial link to it, published by the driver.

uint8 LINK_DISCONNECTED=0  # port closed: no board, link lost, waiting out the reconnect backoff
uint8 LINK_CONNECTING=1    # port open, handshake and board setup in progress
uint8 LINK_CONNECTED=2     # handshake done, status frames arriving

# Per-motor fault bits (also the board's wire-protocol fault bits, see PROTOCOL.md).
uint16 FAULT_DRIVER=1        # MC33926 status flag (SF) asserted
uint16 FAULT_OVERCURRENT=2   # current above its limit
uint16 FAULT_STALL=4         # commanded motion but no encoder motion
uint16 FAULT_TRAVEL_LIMIT=8  # position outside the travel limits
uint16 FAULT_WATCHDOG=16     # no valid frame from the host within the watchdog period
uint16 FAULT_ENCODER=32      # implausible encoder reading

std_msgs/Header header
uint8 link_state          # LINK_* above
string driver_state       # DISCONNECTED, IDLE, ENABLED, FAULT or ESTOP
string fault_reason       # why the driver is in FAULT or ESTOP, empty otherwise
string port               # serial device path
uint16 protocol_version   # reported by the board in HELLO
string firmware_version   # reported by the board in HELLO

string[] motor_names      # one entry per motor, in board order
int32[] positions         # counts, encoder position per motor
float32[] velocities      # counts/s
float32[] currents        # A
uint16[] fault_flags      # FAULT_* bits per motor
bool[] enabled            # motor driver enabled per motor
bool watchdog_tripped     # the board stopped its motors on host silence
uint32 board_uptime       # ms since the board's last reset

uint32 frames_sent        # frames written to the board since the driver started
uint32 frames_received    # valid frames read from the board
uint32 crc_errors         # frames dropped for a bad CRC or bad framing
uint32 timeouts           # requests that got no reply in time
uint32 reconnects         # successful re-handshakes after a lost link
