// Robbit servo brake: the Arduino end of the brake link (see README.md).
// Frames from the host (ENGAGE / RELEASE / PING / CONFIG) drive a hobby servo that
// moves the aluminium block into the flywheel gap; ACK, IN_PLACE and HEARTBEAT go
// back. The protocol and the servo timing model live in brake_protocol.cpp (plain
// C++, unit-tested on the host); this file is only the glue to Serial and Timer1.
//
// The servo pulse is Timer1's hardware PWM on OC1A (pin 9 of an Uno): no Servo
// library (Debian's Arduino packages carry none) and no interrupt jitter on the pulse.
// Fast PWM mode 14, TOP = ICR1, prescaler 8: one timer tick is 0.5 us at 16 MHz, the
// period 20 ms. OCR1A is double-buffered in this mode: a new width goes out with the
// next period's pulse, which is what the board model's ACK time assumes.
#include <Arduino.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "brake_protocol.h"

// ---- configuration (edit for your build; the geometry can also be given with -D) ----
#define BRAKE_BAUD 115200
#define BRAKE_PULSE_MIN_US 750      // Parallax standard servo: 750..2250 us for 0..180 deg
#define BRAKE_PULSE_MAX_US 2250
#ifndef BRAKE_RELEASED_DEG
#define BRAKE_RELEASED_DEG 90       // horn angle with the block out of the gap
#endif
#ifndef BRAKE_ENGAGED_DEG
#define BRAKE_ENGAGED_DEG 150       // horn angle with the block fully across the gap
#endif
#ifndef BRAKE_ENGAGE_TRAVEL_DEG
#define BRAKE_ENGAGE_TRAVEL_DEG 40  // from released until the block blocks the pins
#endif
#ifndef BRAKE_US_PER_DEG
#define BRAKE_US_PER_DEG 3167       // servo speed: 0.19 s / 60 deg unloaded
#endif
#define BRAKE_PULSE_PERIOD_US 20000UL  // servo frame (UL: an int is 16 bits here)
#define BRAKE_FW_VERSION 2          // 2: Timer1 pulse, sequence windows

#if F_CPU != 16000000L
#error "the Timer1 settings below assume a 16 MHz Uno"
#endif
#define TICKS_PER_US 2U  // 16 MHz / prescaler 8

static void write_servo(uint8_t angle_deg, void*) {
  if (angle_deg > 180) angle_deg = 180;
  uint16_t us = BRAKE_PULSE_MIN_US + (uint16_t)(((uint32_t)(BRAKE_PULSE_MAX_US - BRAKE_PULSE_MIN_US) * angle_deg) / 180);
  // the high time is OCR1A + 1 ticks; a 16-bit register write goes through TEMP
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { OCR1A = (uint16_t)(us * TICKS_PER_US - 1); }
}

static void start_pulse_timer(uint8_t first_deg) {
  // init() left Timer1 in 8-bit phase-correct PWM for analogWrite: stop it, and write
  // the first width in normal mode, where OCR1A is not buffered, so that the very
  // first pulse already has it
  TCCR1B = 0;
  TCCR1A = 0;
  write_servo(first_deg, 0);
  ICR1 = (uint16_t)(BRAKE_PULSE_PERIOD_US * TICKS_PER_US - 1);
  TCNT1 = 0;
  DDRB |= _BV(DDB1);  // OC1A = PB1 = Arduino pin 9
  TCCR1A = _BV(COM1A1) | _BV(WGM11);  // non-inverting on OC1A, fast PWM (WGM 14)
  TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);  // prescaler 8: the timer runs from here
}

static brake::BoardConfig make_config() {
  brake::BoardConfig c;
  c.released_deg = BRAKE_RELEASED_DEG;
  c.engaged_deg = BRAKE_ENGAGED_DEG;
  c.engage_travel_deg = BRAKE_ENGAGE_TRAVEL_DEG;
  c.us_per_deg = BRAKE_US_PER_DEG;
  c.pulse_period_us = BRAKE_PULSE_PERIOD_US;
  c.fw_version = BRAKE_FW_VERSION;
  return c;
}

static brake::BrakeBoard board(make_config(), write_servo, 0);

void setup() {
  Serial.begin(BRAKE_BAUD);
  start_pulse_timer(BRAKE_RELEASED_DEG);
  // a period starts when the timer starts: that is the pulse phase reference
  board.begin(micros());
}

void loop() {
  int budget = 32;  // bounded work per loop so that update() runs often
  while (budget-- > 0 && Serial.available() > 0) {
    board.receive_byte((uint8_t)Serial.read(), micros());
  }
  board.update(micros());
  uint8_t buf[16];
  int room = Serial.availableForWrite();
  // never block in Serial.write: send only what fits in the TX buffer now
  while (board.output_pending() > 0 && room > 0) {
    size_t n = board.read_output(buf, (size_t)room < sizeof buf ? (size_t)room : sizeof buf);
    Serial.write(buf, n);
    room -= (int)n;
  }
}
