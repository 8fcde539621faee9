// Hardware-abstraction seam. hal_real.cpp drives the MC33926 carriers and reads the
// encoders and current sense; with -DHEDRA_SIM_PLANT, hal_sim.cpp replaces the motors by a
// simulated plant (DC motor + gearbox + encoder) so that the same control and protocol code
// runs in simavr. Both read the SF pins for real: the simavr runner drives them.
#ifndef HEDRA_HAL_H
#define HEDRA_HAL_H

#include <stdint.h>

void hal_init();
// Position in encoder counts, read atomically.
int32_t hal_encoder_read(uint8_t m);
// Sets the position (ZERO).
void hal_encoder_write(uint8_t m, int32_t counts);
// Bridge outputs: on = D2 high; duty in -1..1 (sign = direction).
void hal_drive(uint8_t m, bool on, float duty);
// MC33926 status flag (active low) asserted, as known now (cheap; called every loop step).
// The MC33926 also pulls SF low while its outputs are disabled (D2 low), so the real board
// reads SF of an enabled motor once its outputs have settled, and of a disabled motor
// through a short brake probe (hal_plant_step runs one every 25 ms, round robin).
bool hal_sf_asserted(uint8_t m);
// The same, measured now: probes a disabled motor (outputs on in brake for 1.5 ms, blocking).
// Used by CLEAR_FAULTS; toggling D2 also clears a fault the MC33926 itself has latched.
bool hal_sf_probe(uint8_t m);
// Motor current from the FB pin, mA.
uint16_t hal_current_ma(uint8_t m);
// Called once per loop period before the control step (outside the D13 timing pulse):
// advances the simulated plant; on the real board, runs the SF probes of disabled motors.
void hal_plant_step();

#endif  // HEDRA_HAL_H
