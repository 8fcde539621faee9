// HEDRA tensegrity arm motor board: Arduino Mega 2560, two Pololu dual MC33926 carriers,
// four Pololu 20D gearmotors with magnetic encoders. Wire protocol v1: ../../PROTOCOL.md.
// Pin map: pins.h. Build with -DHEDRA_SIM_PLANT for the simavr simulated plant.
#include "board.h"

void setup() { board_setup(); }

void loop() { board_loop(); }
