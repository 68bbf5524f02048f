// The IBIS protocol state machine (docs/protocol.md): host frames in, acknowledgements and
// telemetry out, moves stepped in time, heartbeat hold, pedals first.
//
// Plain C++ with the clock passed in (now_ms), so the host tests drive it exactly and the sketch
// only wires it to the UART, the pedal pins and the servo pulses.
#ifndef IBIS_CONTROLLER_H
#define IBIS_CONTROLLER_H

#include <stdint.h>

#include "frame.h"
#include "kinematics.h"

namespace ibis {

// Where the controller's frames go. A frame is written whole or not at all.
class Output {
 public:
  virtual uint16_t space() const = 0;  // bytes that fit now
  virtual void write(const char* data, uint8_t length) = 0;
};

enum Pedal : uint8_t {
  kPedalTiltUp = 0x01,    // A0
  kPedalTiltDown = 0x02,  // A1
  kPedalZoomIn = 0x04,    // A2
  kPedalZoomOut = 0x08,   // A3
  kPedalPanLeft = 0x10,   // A4
  kPedalPanRight = 0x20,  // A5
};

const uint16_t kTelemetryPeriodMs = 20;
const uint16_t kStepPeriodMs = 20;
const uint16_t kPedalPeriodMs = 80;
// A move is dropped after this much host silence, so that the servo pulses (which take a new width
// at the next 20 ms pulse frame, up to 30 ms after a step) stop changing within kHoldWithinMs.
const uint16_t kHeartbeatTimeoutMs = 200;
const uint16_t kHoldWithinMs = 250;
const uint8_t kProtocolVersion = 2;
extern const char kFirmwareName[];

class Controller {
 public:
  explicit Controller(uint8_t reset_flags);

  // Sends the boot frame; telemetry starts at now_ms.
  void begin(uint32_t now_ms, Output& out);
  // One received byte; a completed frame is acted on at once, but steps are left to poll() so
  // that reading bytes stays cheap and the 64-byte receive buffer is emptied every pass.
  void on_byte(uint8_t byte, uint32_t now_ms, Output& out);
  // Pedals (Pedal bits), steps due, the heartbeat and telemetry; call every pass of the loop.
  void poll(uint32_t now_ms, uint8_t pedals, Output& out);

  const Joints& joints() const { return joints_; }
  // Incremented whenever the joints change, so the caller re-times the servo pulses only then.
  uint16_t joints_generation() const { return generation_; }
  uint16_t bad_frames() const { return bad_frames_; }
  uint8_t steps_left() const { return active_ ? left_ : 0; }

 private:
  enum Status : uint8_t {
    kDone, kClamp, kHold, kStop, kSuper, kPedalStop,
    kRejMove, kRejSteps, kRejFormat, kRejPedal, kRejSession,
  };

  void on_frame(const char* body, uint8_t length, uint32_t now_ms, Output& out);
  void start_move(uint16_t seq, char move, uint8_t steps, uint32_t now_ms, Output& out);
  void start_session(uint16_t session, Output& out);
  void take_step(Output& out);
  uint16_t step_joints(char move);  // one step, pose refreshed; returns the clamps
  void finish(Status status, Output& out);
  // An acknowledgement names what it acknowledges: the command (move letter, 'S' for a stop, '-'
  // when unreadable) and the steps asked for (0 for a stop or when unreadable).
  void acknowledge(uint16_t seq, char command, uint8_t requested, Status status, uint8_t steps,
                   uint16_t limits, Output& out);
  void send_boot(Output& out);
  void send_telemetry(uint32_t now_ms, Output& out);
  void send(const char* body, uint8_t length, uint16_t reserve, Output& out);
  void refresh_pose();  // forward kinematics of joints_ into planar_ and pose_

  FrameParser parser_;
  char rx_body_[kHostBodyMax];
  char body_[128];
  char frame_[136];

  Joints joints_;
  PlanarPose planar_;
  ArmPose pose_;
  bool pose_stale_;  // joints moved; forward kinematics not yet redone
  uint16_t generation_;
  uint8_t reset_flags_;

  // The running move.
  bool active_;
  char move_;
  uint16_t seq_;
  uint8_t left_;
  uint8_t requested_;
  uint8_t done_;
  uint16_t clamps_;
  uint32_t next_step_ms_;

  // Acknowledgements of the last kAckHistory ended or rejected commands of this host session, for
  // retries; a session frame N forgets them all.
  struct SentAck {
    uint16_t seq;
    char command;
    uint8_t requested;
    Status status;
    uint8_t steps;
    uint16_t limits;
  };
  static const uint8_t kAckHistory = 4;
  const SentAck* find_ack(uint16_t seq) const;
  void remember_ack(uint16_t seq, char command, uint8_t requested, Status status, uint8_t steps,
                    uint16_t limits);
  SentAck acks_[kAckHistory];
  uint8_t ack_count_;  // valid entries, up to kAckHistory
  uint8_t ack_next_;   // the slot the next one goes to
  bool have_move_seq_;
  uint16_t session_;  // the host session of the last N frame; 0: none since reset

  uint32_t last_host_ms_;
  uint8_t pedals_;
  uint32_t next_pedal_ms_;
  uint8_t pedal_steps_due_;  // pedals still to step in this 80 ms period, one per poll
  uint32_t next_telemetry_ms_;
  uint16_t telemetry_frame_;
  uint16_t bad_frames_;
};

}  // namespace ibis

#endif
