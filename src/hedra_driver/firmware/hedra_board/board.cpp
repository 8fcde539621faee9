#include "board.h"

#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <util/atomic.h>

#include "config.h"
#include "control.h"
#include "hal.h"
#include "pins.h"
#include "protocol.h"

// Timer1 ticks: the loop period is set by the timer, the step itself runs in the main loop
// so that it never blocks the UART receive interrupt (a step takes longer than a byte).
static volatile uint8_t s_ticks;

ISR(TIMER1_COMPA_vect)
{
  if (s_ticks != 0xFF) s_ticks++;
}

static void timer1_start()
{
  // CTC, prescaler 64: 250 kHz / 500 = 500 Hz.
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10);
  OCR1A = (uint16_t)(F_CPU / 64 / HEDRA_LOOP_HZ - 1);
  TCNT1 = 0;
  TIFR1 = _BV(OCF1A);
  TIMSK1 = _BV(OCIE1A);
}

void board_setup()
{
  pinMode(PIN_LOOP_LED, OUTPUT);
  digitalWrite(PIN_LOOP_LED, LOW);
  hal_init();
  control_init();
  protocol_init();
  Serial.begin(HEDRA_BAUD);
  protocol_send_boot_hello();
  timer1_start();
}

void board_loop()
{
  uint8_t ticks;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
  {
    ticks = s_ticks;
    if (ticks) s_ticks = 0;
  }
  // A step that ran late (a long frame, a burst of interrupts) is caught up right away;
  // more than one period behind, the missed steps are counted and dropped.
  if (ticks > 2) {
    const uint16_t missed = (uint16_t)(ticks - 2);
    g_board.loop_overruns = (g_board.loop_overruns > 0xFFFF - missed)
                                ? 0xFFFF
                                : (uint16_t)(g_board.loop_overruns + missed);
    ticks = 2;
  }
  while (ticks--) {
    hal_plant_step();  // the simulated motors (nothing on the real board), outside the D13 pulse
    digitalWrite(PIN_LOOP_LED, HIGH);
    control_step();
    digitalWrite(PIN_LOOP_LED, LOW);
  }
  const uint32_t now = millis();
  protocol_poll(now);
  control_watchdog(now);

  // Nothing to do until the next interrupt (loop tick, received byte, the 1 ms millis tick):
  // idle sleep. The UART, timers and ADC keep running; `sei` then `sleep` is atomic, so an
  // interrupt arriving in between still wakes the CPU at once.
  set_sleep_mode(SLEEP_MODE_IDLE);
  cli();
  if (s_ticks == 0 && !Serial.available()) {
    sleep_enable();
    sei();
    sleep_cpu();
    sleep_disable();
  }
  sei();
}
