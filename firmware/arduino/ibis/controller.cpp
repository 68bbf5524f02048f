#include "controller.h"

namespace ibis {

const char kFirmwareName[] = "ravencam-ibis/0.2.0";

namespace {

const char* const kStatusNames[] = {
    "DONE", "CLAMP", "HOLD", "STOP", "SUPER", "PEDAL",
    "REJ_MOVE", "REJ_STEPS", "REJ_FORMAT", "REJ_PEDAL", "REJ_SESSION",
};

const uint8_t kAckMax = 40;  // the longest acknowledgement frame: $A,65535,R,100,REJ_SESSION,100,1FF*XXXX

// Wrap-safe "a is at or after b" for millisecond clocks.
bool reached(uint32_t now_ms, uint32_t due_ms) { return (int32_t)(now_ms - due_ms) >= 0; }

// The original firmware's pedal order: zoom in, zoom out, tilt up, tilt down, pan left, pan right.
const uint8_t kPedalOrder[6] = {kPedalZoomIn, kPedalZoomOut, kPedalTiltUp, kPedalTiltDown,
                                kPedalPanLeft, kPedalPanRight};
const char kPedalMoves[6] = {'I', 'O', 'U', 'D', 'L', 'R'};

}  // namespace

Controller::Controller(uint8_t reset_flags)
    : parser_(rx_body_, kHostBodyMax), joints_(start_joints()), pose_stale_(false), generation_(0),
      reset_flags_(reset_flags), active_(false), move_(0), seq_(0), left_(0), requested_(0), done_(0),
      clamps_(0), next_step_ms_(0), ack_count_(0), ack_next_(0), have_move_seq_(false), session_(0),
      last_host_ms_(0), pedals_(0),
      next_pedal_ms_(0), pedal_steps_due_(0), next_telemetry_ms_(0), telemetry_frame_(0), bad_frames_(0) {
  refresh_pose();
}

void Controller::begin(uint32_t now_ms, Output& out) {
  last_host_ms_ = now_ms;
  next_telemetry_ms_ = now_ms;
  send_boot(out);
}

void Controller::on_byte(uint8_t byte, uint32_t now_ms, Output& out) {
  switch (parser_.push(byte)) {
    case FrameParser::kFrame:
      on_frame(parser_.body(), parser_.body_length(), now_ms, out);
      break;
    case FrameParser::kDropped:
      ++bad_frames_;
      break;
    case FrameParser::kNone:
      break;
  }
}

void Controller::on_frame(const char* body, uint8_t length, uint32_t now_ms, Output& out) {
  const HostFrame frame = parse_host_frame(body, length);
  const bool sequenced = frame.type == HostFrame::kMove || frame.type == HostFrame::kStop;
  if (frame.type == HostFrame::kUnknown || (sequenced && !frame.has_seq)) {
    ++bad_frames_;
    return;
  }
  last_host_ms_ = now_ms;
  if (frame.type == HostFrame::kHeartbeat) return;
  if (frame.type == HostFrame::kVersion) {
    send_boot(out);
    return;
  }
  if (frame.type == HostFrame::kSession) {
    start_session(frame.seq, out);
    return;
  }
  const char command = frame.type == HostFrame::kStop ? 'S' : (frame.move ? frame.move : '-');
  if (session_ == 0) {
    // No host session yet: a sequence number cannot say whether this is a retry of an earlier
    // host's command, so nothing runs until the host opened its session (N).
    acknowledge(frame.seq, command, frame.steps, kRejSession, 0, 0, out);
    return;
  }
  // A retry is never executed twice: a running command answers once, when it ends; an ended or
  // rejected one of this session gets its acknowledgement again.
  if (active_ && seq_ == frame.seq) return;
  const SentAck* sent = find_ack(frame.seq);
  if (sent) {
    acknowledge(sent->seq, sent->command, sent->requested, sent->status, sent->steps, sent->limits, out);
    return;
  }
  Status reject = kDone;
  switch (frame.reject) {
    case HostFrame::kRejectMove: reject = kRejMove; break;
    case HostFrame::kRejectSteps: reject = kRejSteps; break;
    case HostFrame::kRejectFormat: reject = kRejFormat; break;
    case HostFrame::kNoReject:
      if (frame.type == HostFrame::kMove && pedals_ != 0) reject = kRejPedal;
      break;
  }
  if (reject != kDone) {
    remember_ack(frame.seq, command, frame.steps, reject, 0, 0);
    acknowledge(frame.seq, command, frame.steps, reject, 0, 0, out);
    return;
  }
  if (frame.type == HostFrame::kStop) {
    if (active_) finish(kStop, out);
    remember_ack(frame.seq, 'S', 0, kDone, 0, 0);
    acknowledge(frame.seq, 'S', 0, kDone, 0, 0, out);
    return;
  }
  start_move(frame.seq, frame.move, frame.steps, now_ms, out);
}

void Controller::start_move(uint16_t seq, char move, uint8_t steps, uint32_t now_ms, Output& out) {
  if (active_) finish(kSuper, out);
  active_ = true;
  have_move_seq_ = true;
  seq_ = seq;
  move_ = move;
  left_ = steps;
  requested_ = steps;
  done_ = 0;
  clamps_ = 0;
  next_step_ms_ = now_ms;  // the first step in this pass's poll()
}

void Controller::start_session(uint16_t session, Output& out) {
  // A new host: its sequence numbers start again, so nothing of the last host is a retry any more.
  if (active_) finish(kStop, out);
  ack_count_ = 0;
  ack_next_ = 0;
  have_move_seq_ = false;
  session_ = session;
  send_boot(out);
}

uint16_t Controller::step_joints(char move) {
  const Joints before = joints_;
  const uint16_t clamps = step(joints_, move, planar_);
  if (before.base_crad != joints_.base_crad || before.bottom_crad != joints_.bottom_crad ||
      before.top_rad != joints_.top_rad || before.actuator_pos != joints_.actuator_pos) {
    pose_stale_ = true;  // the forward kinematics wait for the next pass
    ++generation_;
  }
  return clamps;
}

void Controller::take_step(Output& out) {
  clamps_ |= step_joints(move_);
  ++done_;
  --left_;
  if (left_ == 0) finish(clamps_ ? kClamp : kDone, out);
}

void Controller::finish(Status status, Output& out) {
  active_ = false;
  remember_ack(seq_, move_, requested_, status, done_, clamps_);
  acknowledge(seq_, move_, requested_, status, done_, clamps_, out);
}

const Controller::SentAck* Controller::find_ack(uint16_t seq) const {
  for (uint8_t i = 0; i < ack_count_; ++i) {
    if (acks_[i].seq == seq) return &acks_[i];
  }
  return 0;
}

void Controller::remember_ack(uint16_t seq, char command, uint8_t requested, Status status,
                              uint8_t steps, uint16_t limits) {
  SentAck& slot = acks_[ack_next_];
  slot.seq = seq;
  slot.command = command;
  slot.requested = requested;
  slot.status = status;
  slot.steps = steps;
  slot.limits = limits;
  ack_next_ = (uint8_t)((ack_next_ + 1) % kAckHistory);
  if (ack_count_ < kAckHistory) ++ack_count_;
}

void Controller::acknowledge(uint16_t seq, char command, uint8_t requested, Status status,
                             uint8_t steps, uint16_t limits, Output& out) {
  TextWriter body(body_, sizeof body_);
  body.str("A,");
  body.u32(seq);
  body.put(',');
  body.put(command);
  body.put(',');
  body.u32(requested);
  body.put(',');
  body.str(kStatusNames[status]);
  body.put(',');
  body.u32(steps);
  body.put(',');
  body.hex(limits, 3);
  send(body.data(), body.length(), 0, out);
}

void Controller::send_boot(Output& out) {
  TextWriter body(body_, sizeof body_);
  body.str("B,");
  body.u32(kProtocolVersion);
  body.put(',');
  body.str(kFirmwareName);
  body.put(',');
  body.hex(reset_flags_, 2);
  body.put(',');
  if (session_) {
    body.u32(session_);
  } else {
    body.put('-');
  }
  send(body.data(), body.length(), 0, out);
}

void Controller::poll(uint32_t now_ms, uint8_t pedals, Output& out) {
  const bool pressed_now = pedals != 0 && pedals_ == 0;
  pedals_ = pedals;
  if (pedals_ == 0) pedal_steps_due_ = 0;
  if (pedals_ != 0 && active_) finish(kPedalStop, out);
  if (active_ && (uint32_t)(now_ms - last_host_ms_) >= kHeartbeatTimeoutMs) finish(kHold, out);
  if (pedals_ != 0) {
    if (pressed_now) next_pedal_ms_ = now_ms;
    if (reached(now_ms, next_pedal_ms_)) {
      next_pedal_ms_ = now_ms + kPedalPeriodMs;
      pedal_steps_due_ = pedals_;
    }
    pedal_steps_due_ &= pedals_;
  }

  // Each pass does at most one of the jobs that cost milliseconds of float maths — the forward
  // kinematics after a step, a step, a telemetry frame — so that fewer than 64 bytes can arrive
  // during a pass. What is due waits for the next pass (a pass is a few ms; periods are 20 ms).
  if (pose_stale_) {
    refresh_pose();
    return;
  }
  if (pedal_steps_due_) {
    // Pedals in the original's order, one step per pass.
    for (uint8_t i = 0; i < 6; ++i) {
      if (pedal_steps_due_ & kPedalOrder[i]) {
        pedal_steps_due_ &= (uint8_t)~kPedalOrder[i];
        step_joints(kPedalMoves[i]);
        return;
      }
    }
  }
  if (active_ && reached(now_ms, next_step_ms_)) {
    next_step_ms_ += kStepPeriodMs;
    take_step(out);
    return;
  }
  if (reached(now_ms, next_telemetry_ms_)) {
    // After a stall, one frame now; the counter still advances once per period.
    send_telemetry(now_ms, out);
    while (reached(now_ms, next_telemetry_ms_)) {
      next_telemetry_ms_ += kTelemetryPeriodMs;
      ++telemetry_frame_;
    }
  }
}

void Controller::send_telemetry(uint32_t now_ms, Output& out) {
  TextWriter body(body_, sizeof body_);
  body.str("T,");
  body.u32(telemetry_frame_);
  body.put(',');
  body.u32(now_ms);
  body.put(',');
  body.fixed(crad_to_rad(joints_.base_crad), 4);
  body.put(',');
  body.fixed(crad_to_rad(joints_.bottom_crad), 4);
  body.put(',');
  body.fixed(joints_.top_rad, 4);
  body.put(',');
  body.u32((uint32_t)joints_.actuator_pos);
  body.put(',');
  body.fixed(actuator_z_in(joints_.actuator_pos) * kInchMm, 1);
  for (uint8_t i = 0; i < 3; ++i) {
    body.put(',');
    body.fixed(pose_.cam_mm[i], 1);
  }
  for (uint8_t i = 0; i < 3; ++i) {
    body.put(',');
    body.fixed(pose_.sight[i], 4);
  }
  body.put(',');
  body.hex(limits_now(joints_), 3);
  body.put(',');
  body.hex(pedals_, 2);
  body.put(',');
  if (have_move_seq_) {
    body.u32(seq_);
  } else {
    body.put('-');
  }
  body.put(',');
  body.u32(active_ ? left_ : 0);
  body.put(',');
  body.u32(bad_frames_);
  // Leave room for two acknowledgements (a superseded move and the new one) behind it.
  send(body.data(), body.length(), 2 * kAckMax, out);
}

void Controller::send(const char* body, uint8_t length, uint16_t reserve, Output& out) {
  const uint8_t n = encode_frame(body, length, frame_, sizeof frame_);
  if (n == 0 || out.space() < (uint16_t)n + reserve) return;
  out.write(frame_, n);
}

void Controller::refresh_pose() {
  planar_ = forward(joints_);
  pose_ = arm_pose(joints_, planar_);
  pose_stale_ = false;
}

}  // namespace ibis
