#ifdef __AVR__

#include "servo_timer1.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

namespace ibis {
namespace servo_timer1 {

namespace {

const uint16_t kFrameTicks = kServoFramePeriodUs * kTicksPerUs;  // 40000
// The compare fires this many ticks (12 us) before an edge; the interrupt then waits for the edge's
// exact tick. Another interrupt running when it fires (UART, millis: up to ~8 us) would otherwise
// shift that edge and jitter the width.
const uint16_t kLeadTicks = 24;

volatile uint16_t pending_ticks[kServoChannels];
uint16_t active_ticks[kServoChannels];
uint8_t phase = kServoChannels;  // channel whose pulse is high; kServoChannels: frame gap
uint16_t frame_start;
uint16_t next_edge;  // Timer1 tick of the coming edge

// Pins 9, 10, 11 (PB1..PB3) and 6 (PD6), in channel order.
inline void pin_high(uint8_t channel) {
  switch (channel) {
    case 0: PORTB |= _BV(PB1); break;
    case 1: PORTB |= _BV(PB2); break;
    case 2: PORTB |= _BV(PB3); break;
    default: PORTD |= _BV(PD6); break;
  }
}

inline void pin_low(uint8_t channel) {
  switch (channel) {
    case 0: PORTB &= ~_BV(PB1); break;
    case 1: PORTB &= ~_BV(PB2); break;
    case 2: PORTB &= ~_BV(PB3); break;
    default: PORTD &= ~_BV(PD6); break;
  }
}

}  // namespace

void begin(const uint16_t ticks[kServoChannels]) {
  PORTB &= ~(_BV(PB1) | _BV(PB2) | _BV(PB3));
  PORTD &= ~_BV(PD6);
  DDRB |= _BV(DDB1) | _BV(DDB2) | _BV(DDB3);
  DDRD |= _BV(DDD6);
  set(ticks);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    // Normal mode, no output-compare pins (the Arduino core set Timer1 up for analogWrite).
    TCCR1A = 0;
    TCCR1B = _BV(CS11);
    phase = kServoChannels;
    next_edge = TCNT1 + 100;
    OCR1A = next_edge - kLeadTicks;
    TIFR1 = _BV(OCF1A);
    TIMSK1 |= _BV(OCIE1A);
  }
}

void set(const uint16_t ticks[kServoChannels]) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    for (uint8_t i = 0; i < kServoChannels; ++i) pending_ticks[i] = ticks[i];
  }
}

}  // namespace servo_timer1
}  // namespace ibis

using namespace ibis::servo_timer1;

// Each edge time is the previous edge plus a width, never "now" plus one, so interrupt latency
// does not accumulate into the widths or the 20 ms period.
ISR(TIMER1_COMPA_vect) {
  const uint16_t edge = next_edge;
  while ((int16_t)(TCNT1 - edge) < 0) {
  }
  if (phase == ibis::kServoChannels) {
    pin_high(0);
    frame_start = edge;
    for (uint8_t i = 0; i < ibis::kServoChannels; ++i) active_ticks[i] = pending_ticks[i];
    phase = 0;
    next_edge = edge + active_ticks[0];
  } else {
    pin_low(phase);
    if (++phase < ibis::kServoChannels) {
      pin_high(phase);
      next_edge = edge + active_ticks[phase];
    } else {
      next_edge = frame_start + kFrameTicks;
    }
  }
  OCR1A = next_edge - kLeadTicks;
}

#endif  // __AVR__
