// Joint state -> the four 50 Hz servo pulse widths, as the original firmware's Servo.write() calls.
//
// Plain C++ for the AVR and the host. Servo degrees map to microseconds like the Arduino Servo
// library's defaults: 0 deg -> 544 us, 180 deg -> 2400 us, linear; but without rounding to whole
// degrees. Widths are counted in Timer1 ticks of 0.5 us (16 MHz / 8).
#ifndef IBIS_SERVO_PULSE_H
#define IBIS_SERVO_PULSE_H

#include <stdint.h>

#include "kinematics.h"

namespace ibis {

// Pulse channels, in the order Timer1 sends them within each 20 ms frame.
enum ServoChannel : uint8_t {
  kChannelActuator = 0,  // pin 9  (PB1)
  kChannelTop = 1,       // pin 10 (PB2)
  kChannelBottom = 2,    // pin 11 (PB3)
  kChannelBase = 3,      // pin 6  (PD6)
  kServoChannels = 4,
};

const uint16_t kServoFramePeriodUs = 20000;
const uint16_t kServoMinPulseUs = 544;
const uint16_t kServoMaxPulseUs = 2400;
const uint8_t kTicksPerUs = 2;

// Servo write angles of the original: bottom 180 deg - theta, top 170 deg - theta, base theta,
// each constrained to 10..170 deg; the actuator is written its position 40..145 directly.
real servo_degrees(const Joints& joints, ServoChannel channel);

// Pulse width of `degrees` (clamped to 0..180) in 0.5 us ticks.
uint16_t pulse_ticks(real degrees);

void pulse_widths(const Joints& joints, uint16_t ticks[kServoChannels]);

}  // namespace ibis

#endif
