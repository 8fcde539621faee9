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
// MC33926 status flag (active low) asserted.
bool hal_sf_asserted(uint8_t m);
// Motor current from the FB pin, mA.
uint16_t hal_current_ma(uint8_t m);
// Called once per loop period before the control step (outside the D13 timing pulse): advances the simulated plant
// (no-op on the real board).
void hal_plant_step();

#endif  // HEDRA_HAL_H
