// Four servo pulse trains at 50 Hz from Timer1 on the ATmega328P (the Servo library is not used).
//
// Timer1 runs free at 2 MHz (prescaler 8); its compare-A interrupt raises each channel's pin in turn
// for its width and lowers it, then waits for the end of the 20 ms frame. Widths are latched at the
// start of a frame, so a pulse is never cut by an update. AVR only.
#ifndef IBIS_SERVO_TIMER1_H
#define IBIS_SERVO_TIMER1_H

#include <stdint.h>

#include "servo_pulse.h"

namespace ibis {
namespace servo_timer1 {

// Sets the four pins as outputs and starts the pulses with these widths (0.5 us ticks).
void begin(const uint16_t ticks[kServoChannels]);

// New widths, sent from the next 20 ms frame on.
void set(const uint16_t ticks[kServoChannels]);

}  // namespace servo_timer1
}  // namespace ibis

#endif
