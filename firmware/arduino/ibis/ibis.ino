// IBIS camera arm firmware (ravencam): framed protocol at 115200 baud, see docs/protocol.md and
// docs/firmware.md. Runs unchanged on an Arduino Uno R3 and in simavr.
//
// Pins: linear actuator 9, top servo 10, bottom servo 11, base servo 6 (50 Hz servo pulses from
// Timer1); pedals A0 tilt up, A1 tilt down, A2 zoom in, A3 zoom out, A4 pan left, A5 pan right
// (active high); LED 13 lit while the arm moves.
#include <avr/io.h>
#include <avr/wdt.h>

#include "controller.h"
#include "servo_pulse.h"
#include "servo_timer1.h"

namespace {

// MCUSR must be read and cleared before anything else, and the watchdog stopped: after a watchdog
// reset it stays enabled at its shortest period and would reset the board again during start-up.
uint8_t reset_flags __attribute__((section(".noinit")));

void capture_reset_flags() __attribute__((naked, used, section(".init3")));
void capture_reset_flags() {
  reset_flags = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

// Frames queue here and go to Serial only as fast as its 64-byte transmit buffer takes them, so
// the loop never waits on the line.
class SerialOutput : public ibis::Output {
 public:
  uint16_t space() const override { return 255 - (uint8_t)(head_ - tail_); }
  void write(const char* data, uint8_t length) override {
    for (uint8_t i = 0; i < length; ++i) ring_[head_++] = data[i];
  }
  void drain() {
    int room = Serial.availableForWrite();
    while (room-- > 0 && head_ != tail_) Serial.write((uint8_t)ring_[tail_++]);
  }

 private:
  char ring_[256];
  uint8_t head_ = 0;  // uint8_t indices wrap with the 256-byte ring
  uint8_t tail_ = 0;
};

const uint8_t kLedPin = 13;
const uint8_t kPedalMask = 0x3F;  // A0..A5 are PC0..PC5

// Constructed after .init3, so it sees the captured flags.
ibis::Controller controller(reset_flags);
SerialOutput output;
uint16_t pulses_generation;

void update_pulses() {
  uint16_t ticks[ibis::kServoChannels];
  ibis::pulse_widths(controller.joints(), ticks);
  ibis::servo_timer1::set(ticks);
  pulses_generation = controller.joints_generation();
}

}  // namespace

void setup() {
  pinMode(kLedPin, OUTPUT);
  DDRC &= ~kPedalMask;   // pedals: inputs, no pull-ups (the pedal box drives them high)
  PORTC &= ~kPedalMask;

  uint16_t ticks[ibis::kServoChannels];
  ibis::pulse_widths(controller.joints(), ticks);
  ibis::servo_timer1::begin(ticks);
  pulses_generation = controller.joints_generation();

  Serial.begin(115200);
  wdt_enable(WDTO_250MS);
  controller.begin(millis(), output);
}

void loop() {
#ifdef IBIS_LOOP_PROBE
  // Diagnostic build (make EXTRA_DEFS=-DIBIS_LOOP_PROBE): pin 13 toggles every pass, so its high
  // time is the length of a pass; the tests measure the longest one in simavr.
  PINB = _BV(PB5);
#endif
#ifdef IBIS_HANG_PROBE
  // Diagnostic build: all six pedals at once hang the loop, for the watchdog test.
  if ((PINC & kPedalMask) == kPedalMask) for (;;) {
    }
#endif
  wdt_reset();
  const uint32_t now_ms = millis();
  // Empty the receive buffer every pass: it holds 64 bytes, about 5.5 ms of a busy line.
  while (Serial.available() > 0) controller.on_byte((uint8_t)Serial.read(), now_ms, output);
  controller.poll(now_ms, PINC & kPedalMask, output);
  if (controller.joints_generation() != pulses_generation) update_pulses();
#ifndef IBIS_LOOP_PROBE
  digitalWrite(kLedPin, controller.steps_left() > 0 || (PINC & kPedalMask) ? HIGH : LOW);
#endif
  output.drain();
}
