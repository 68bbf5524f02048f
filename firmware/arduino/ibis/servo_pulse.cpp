#include "servo_pulse.h"

namespace ibis {

namespace {

const real kDegPerRad = 180.0 / kPi;

real constrain_write(real degrees) {
  // The original constrains every servo write to its 10..170 deg servo limits.
  return degrees < 10 ? 10 : (degrees > 170 ? 170 : degrees);
}

}  // namespace

real servo_degrees(const Joints& joints, ServoChannel channel) {
  switch (channel) {
    case kChannelActuator: return joints.actuator_pos;
    case kChannelTop: return constrain_write(170 - joints.top_rad * kDegPerRad);
    case kChannelBottom: return constrain_write(180 - crad_to_rad(joints.bottom_crad) * kDegPerRad);
    default: return constrain_write(crad_to_rad(joints.base_crad) * kDegPerRad);
  }
}

uint16_t pulse_ticks(real degrees) {
  if (degrees < 0) degrees = 0;
  if (degrees > 180) degrees = 180;
  const real us = kServoMinPulseUs + degrees * (real)(kServoMaxPulseUs - kServoMinPulseUs) / 180;
  return (uint16_t)(us * kTicksPerUs + (real)0.5);
}

void pulse_widths(const Joints& joints, uint16_t ticks[kServoChannels]) {
  for (uint8_t channel = 0; channel < kServoChannels; ++channel) {
    ticks[channel] = pulse_ticks(servo_degrees(joints, (ServoChannel)channel));
  }
}

}  // namespace ibis
