// Host-side driver of the firmware's plain C++ units, for the tests (tests/firmware/) and for
// regenerating firmware/vectors/ibis_kinematics.json. Built with `make -C firmware/arduino host`.
//
//   ibis_host vectors              the shared kinematics vectors, as JSON, on stdout
//   ibis_host parse [BODY_MAX]     stdin bytes through FrameParser: "FRAME <body>" / "DROP" lines
//   ibis_host flipcheck [BODY_MAX] each stdin line is a frame; no single or double bit flip and no
//                                  burst of up to 16 bits may come out as a valid message; counts
//   ibis_host controller           drives a Controller from a script on stdin (see run_controller)
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <algorithm>
#include <string>
#include <vector>

#include "controller.h"
#include "frame.h"
#include "kinematics.h"
#include "servo_pulse.h"

using namespace ibis;

namespace {

// ---------------------------------------------------------------------------------------- vectors

void print_joints(const Joints& j) {
  printf("{\"base_rad\": %.2f, \"bottom_rad\": %.2f, \"top_rad\": %.12f, \"actuator_pos\": %d}",
         crad_to_rad(j.base_crad), crad_to_rad(j.bottom_crad), j.top_rad, j.actuator_pos);
}

void print_pose_fields(const Joints& j) {
  const PlanarPose p = forward(j);
  const ArmPose a = arm_pose(j, p);
  printf("\"z_in\": %.12f, \"lower_end_in\": [%.12f, %.12f], \"upper_end_in\": [%.12f, %.12f], "
         "\"camera_point_in\": [%.12f, %.12f], \"sight_plane\": [%.12f, %.12f], "
         "\"camera_point_mm\": [%.9f, %.9f, %.9f], \"sight_vector\": [%.12f, %.12f, %.12f], "
         "\"limits\": %u, \"pulse_ticks\": [",
         actuator_z_in(j.actuator_pos), p.lower_x_in, p.lower_y_in, p.upper_x_in, p.upper_y_in,
         p.cam_x_in, p.cam_y_in, p.sight_x, p.sight_y, a.cam_mm[0], a.cam_mm[1], a.cam_mm[2],
         a.sight[0], a.sight[1], a.sight[2], limits_now(j));
  uint16_t ticks[kServoChannels];
  pulse_widths(j, ticks);
  for (int c = 0; c < kServoChannels; ++c) printf(c ? ", %u" : "%u", ticks[c]);
  printf("]");
}

// Distance of the unrounded actuator position from the nearest integer after a zoom/tilt step:
// where it is tiny, 32-bit float on the AVR could truncate to the other integer.
double pos_margin(const Joints& before, char move) {
  if (move == 'L' || move == 'R') return 0.5;
  Joints probe = before;
  const PlanarPose now = forward(probe);
  double x = now.upper_x_in, y = now.upper_y_in;
  int bottom = probe.bottom_crad;
  if (move == 'I') { bottom -= 2; x += 0.25; }
  if (move == 'O') { bottom += 2; x -= 0.25; }
  if (move == 'U') { bottom += 2; y += 0.25; }
  if (move == 'D') { bottom -= 2; y -= 0.25; }
  if (bottom < kAngleMinCrad) bottom = kAngleMinCrad;
  if (bottom > kAngleMaxCrad) bottom = kAngleMaxCrad;
  const double lower = bottom * 0.01 - kLowerArmOffsetRad;
  const double dx = x - kLowerArmIn * cos(lower), dy = y - kLowerArmIn * sin(lower);
  const double r2 = dx * dx + dy * dy;
  if (r2 <= 2.25) return 0.5;
  const double raw = 45.02 + 18.1818 * (sqrt(r2 - 2.25) - 9.25);
  return fabs(raw - floor(raw + 0.5));
}

struct Sequence {
  const char* name;
  const char* note;
  std::string moves;
};

std::string repeat(char move, int n) { return std::string(n, move); }

int print_vectors() {
  std::vector<Sequence> sequences;
  sequences.push_back({"zoom_in_then_out", "ten zoom-in steps, ten zoom-out", repeat('I', 10) + repeat('O', 10)});
  sequences.push_back({"tilt_up_then_down", "eight tilt-up steps, twelve tilt-down", repeat('U', 8) + repeat('D', 12)});
  sequences.push_back({"pan_left_then_right", "pan both ways", repeat('L', 10) + repeat('R', 20)});
  sequences.push_back({"mixed", "every move letter, interleaved", "IIUULLDDOORRIUDOLRIIDD"});
  sequences.push_back({"base_max", "pan left past the base maximum", repeat('L', 72)});
  sequences.push_back({"base_min", "pan right past the base minimum", repeat('R', 72)});
  sequences.push_back({"bottom_max", "zoom out and tilt up at the start pose: the bottom servo sits at its maximum", "OU"});
  sequences.push_back({"zoom_in_far", "zoom in until the actuator reaches its maximum", repeat('I', 40)});
  sequences.push_back({"tilt_down_far", "tilt down far", repeat('D', 40)});
  sequences.push_back({"zoom_in_tilt_up_far", "zoom in, then tilt up to the top servo's limit", repeat('I', 20) + repeat('U', 60)});
  sequences.push_back({"tilt_down_to_bottom_min", "zoom in, then tilt down to the bottom minimum", repeat('I', 20) + repeat('D', 130)});

  printf("{\n  \"schema\": \"ravencam-ibis-kinematics/1\",\n");
  printf("  \"generator\": \"firmware/host/ibis_host.cpp (make -C firmware/arduino host; ibis_host vectors)\",\n");
  printf("  \"start\": ");
  print_joints(start_joints());
  printf(",\n  \"forward\": [\n");
  // Joint states spread over the whole range by a fixed linear congruential sequence.
  uint32_t lcg = 12345;
  const int kForwardCases = 40;
  for (int i = 0; i < kForwardCases; ++i) {
    Joints j;
    if (i == 0) {
      j = start_joints();
    } else {
      lcg = lcg * 1103515245u + 12345u;
      j.base_crad = (int16_t)(kAngleMinCrad + (lcg >> 8) % 281);
      lcg = lcg * 1103515245u + 12345u;
      j.bottom_crad = (int16_t)(kAngleMinCrad + (lcg >> 8) % 281);
      lcg = lcg * 1103515245u + 12345u;
      j.top_rad = kAngleMinRad + (kAngleMaxRad - kAngleMinRad) * ((lcg >> 8) % 10001) / 10000.0;
      lcg = lcg * 1103515245u + 12345u;
      j.actuator_pos = (int16_t)(kActuatorPosMin + (lcg >> 8) % 106);
    }
    printf("    {\"joints\": ");
    print_joints(j);
    printf(", ");
    print_pose_fields(j);
    printf("}%s\n", i + 1 < kForwardCases ? "," : "");
  }
  printf("  ],\n  \"sequences\": [\n");
  double worst_margin = 1.0;
  for (size_t s = 0; s < sequences.size(); ++s) {
    const Sequence& seq = sequences[s];
    printf("    {\"name\": \"%s\", \"note\": \"%s\", \"moves\": \"%s\", \"steps\": [\n", seq.name,
           seq.note, seq.moves.c_str());
    Joints j = start_joints();
    for (size_t k = 0; k < seq.moves.size(); ++k) {
      const char move = seq.moves[k];
      const double margin = pos_margin(j, move);
      if (margin < worst_margin) worst_margin = margin;
      const uint16_t clamps = step(j, move);
      printf("      {\"move\": \"%c\", \"clamps\": %u, \"joints\": ", move, clamps);
      print_joints(j);
      printf(", ");
      print_pose_fields(j);
      printf("}%s\n", k + 1 < seq.moves.size() ? "," : "");
    }
    printf("    ]}%s\n", s + 1 < sequences.size() ? "," : "");
  }
  printf("  ],\n  \"min_actuator_rounding_margin\": %.6f\n}\n", worst_margin);
  if (worst_margin < 1e-3) {
    fprintf(stderr, "a step's actuator position is within %.2g of an integer: the AVR's float "
                    "may round it the other way; change the sequences\n", worst_margin);
    return 1;
  }
  return 0;
}

// ------------------------------------------------------------------------------------------ codec

void print_event(FrameParser::Event event, const FrameParser& parser) {
  if (event == FrameParser::kFrame) {
    printf("FRAME %.*s\n", parser.body_length(), parser.body());
  } else if (event == FrameParser::kDropped) {
    printf("DROP\n");
  }
}

int run_parse(uint8_t body_max) {
  std::vector<char> buffer(body_max);
  FrameParser parser(buffer.data(), body_max);
  int c;
  while ((c = getchar()) != EOF) print_event(parser.push((uint8_t)c), parser);
  return 0;
}

// The field layout of every frame type (docs/protocol.md), as a receiver checks it after the CRC:
// u unsigned, q unsigned or '-', fN signed fixed-point with N decimals, hN N upper-case hex digits,
// t text, s an acknowledgement status, c a command letter (I O U D L R, S for a stop, - unreadable). A '$' made by a corruption starts a new, shorter frame that
// the CRC alone passes with probability 2^-16; its layout almost never fits.
bool field_fits(const std::string& field, const char* kind) {
  if (field.empty()) return false;
  const auto digits = [](const std::string& text) {
    if (text.empty()) return false;
    for (char c : text) if (c < '0' || c > '9') return false;
    return true;
  };
  switch (kind[0]) {
    case 'u': return digits(field) && field.size() <= 10;
    case 'q': return field == "-" || (digits(field) && field.size() <= 5);
    case 't': return true;
    case 'c': return field.size() == 1 && strchr("IOUDLRS-", field[0]) != NULL;
    case 'h': {
      if (field.size() != (size_t)(kind[1] - '0')) return false;
      for (char c : field) if (!((c >= '0' && c <= '9') || (c >= 'A' && c <= 'F'))) return false;
      return true;
    }
    case 's': {
      static const char* const kStatuses[] = {"DONE", "CLAMP", "HOLD", "STOP", "SUPER", "PEDAL",
                                              "REJ_MOVE", "REJ_STEPS", "REJ_FORMAT", "REJ_PEDAL",
                                              "REJ_SESSION"};
      for (const char* status : kStatuses) if (field == status) return true;
      return false;
    }
    case 'f': {
      const std::string magnitude = field[0] == '-' ? field.substr(1) : field;
      const size_t dot = magnitude.find('.');
      const size_t decimals = (size_t)(kind[1] - '0');
      return dot != std::string::npos && dot > 0 && digits(magnitude.substr(0, dot)) &&
             magnitude.size() - dot - 1 == decimals && digits(magnitude.substr(dot + 1));
    }
  }
  return false;
}

bool layout_fits(const char* body, uint8_t length, const char* const* kinds, size_t count) {
  std::vector<std::string> fields(1);
  for (uint8_t i = 0; i < length; ++i) {
    if (body[i] == ',') fields.emplace_back(); else fields.back() += body[i];
  }
  if (fields.size() != count + 1 || fields[0].size() != 1) return false;
  for (size_t i = 0; i < count; ++i) if (!field_fits(fields[i + 1], kinds[i])) return false;
  return true;
}

// True for a body that a receiver would act on: a valid host frame or a valid firmware frame.
bool message_valid(const char* body, uint8_t length) {
  static const char* const kTelemetry[] = {"u", "u", "f4", "f4", "f4", "u", "f1", "f1", "f1", "f1",
                                           "f4", "f4", "f4", "h3", "h2", "q", "u", "u"};
  static const char* const kAck[] = {"u", "c", "u", "s", "u", "h3"};
  static const char* const kBoot[] = {"u", "t", "h2", "q"};
  if (length == 0) return false;
  switch (body[0]) {
    case 'T': return layout_fits(body, length, kTelemetry, 18);
    case 'A': return layout_fits(body, length, kAck, 6);
    case 'B': return layout_fits(body, length, kBoot, 4);
    default: {
      const HostFrame frame = parse_host_frame(body, length);
      if (frame.type == HostFrame::kUnknown) return false;
      const bool sequenced = frame.type == HostFrame::kMove || frame.type == HostFrame::kStop;
      return !sequenced || (frame.has_seq && frame.reject == HostFrame::kNoReject);
    }
  }
}

// Every corrupted copy of a frame goes to a parser that has seen the unchanged prefix (restored
// from a snapshot), then the rest of the copy, then the '$' of a following frame, which cuts a copy
// whose '\n' was hit. `accepted` counts copies that came out as a frame.
class FlipChecker {
 public:
  FlipChecker(const std::vector<uint8_t>& frame, uint8_t body_max)
      : frame_(frame), buffer_(body_max), work_(frame) {
    FrameParser parser(buffer_.data(), body_max);
    for (size_t i = 0; i <= frame_.size(); ++i) {
      snapshots_.push_back(parser);
      saved_.push_back(buffer_);
      if (i < frame_.size()) parser.push(frame_[i]);
    }
  }

  bool clean_accepted() { return run(0) == 2; }

  void flip(size_t bit) {
    work_[bit / 8] ^= (uint8_t)(0x80 >> (bit % 8));
    if (bit / 8 < first_) first_ = bit / 8;
  }

  // Runs the current copy, counts it, and restores the copy to the original.
  void check() {
    const int verdict = run(first_);
    codec_only += verdict == 1;
    if (verdict == 2) {
      ++accepted;
      fprintf(stderr, "accepted corrupted copy: ");
      fwrite(work_.data(), 1, work_.size(), stderr);
    }
    ++tried;
    for (size_t i = first_; i < work_.size(); ++i) work_[i] = frame_[i];
    first_ = work_.size();
  }

  unsigned long accepted = 0;    // corrupted copies taken as a valid message
  unsigned long codec_only = 0;  // corrupted copies whose CRC passed but whose layout did not
  unsigned long tried = 0;

 private:
  // 0: nothing accepted; 1: the codec passed a frame but its layout is wrong; 2: a valid message.
  int run(size_t from) {
    FrameParser parser = snapshots_[from];
    std::copy(saved_[from].begin(), saved_[from].end(), buffer_.begin());
    int result = 0;
    for (size_t i = from; i <= work_.size(); ++i) {
      const uint8_t byte = i < work_.size() ? work_[i] : '$';
      if (parser.push(byte) == FrameParser::kFrame) {
        const int verdict = message_valid(parser.body(), parser.body_length()) ? 2 : 1;
        if (verdict > result) result = verdict;
      }
    }
    return result;
  }

  const std::vector<uint8_t> frame_;
  std::vector<char> buffer_;
  std::vector<uint8_t> work_;
  std::vector<FrameParser> snapshots_;
  std::vector<std::vector<char> > saved_;
  size_t first_ = (size_t)-1;
};

int run_flipcheck(uint8_t body_max) {
  char line[512];
  int failures = 0;
  while (fgets(line, sizeof line, stdin)) {
    const std::vector<uint8_t> frame(line, line + strlen(line));
    if (frame.empty()) continue;
    FlipChecker checker(frame, body_max);
    if (!checker.clean_accepted()) {
      printf("CLEAN-REJECTED %s", line);
      ++failures;
      continue;
    }
    const size_t bits = frame.size() * 8;
    unsigned long single = 0, pairs = 0, bursts = 0;
    for (size_t a = 0; a < bits; ++a) {
      checker.flip(a);
      checker.check();
      ++single;
      for (size_t b = a + 1; b < bits; ++b) {
        checker.flip(a);
        checker.flip(b);
        checker.check();
        ++pairs;
      }
    }
    // A burst of length L (3..16; 1 and 2 are the flips above) flips its first and last bit and
    // any subset of the L-2 bits between.
    for (size_t length = 3; length <= 16; ++length) {
      for (size_t a = 0; a + length <= bits; ++a) {
        const uint32_t inner = (uint32_t)1 << (length - 2);
        for (uint32_t mask = 0; mask < inner; ++mask) {
          checker.flip(a);
          checker.flip(a + length - 1);
          for (size_t k = 0; k < length - 2; ++k) if (mask & (1u << k)) checker.flip(a + 1 + k);
          checker.check();
          ++bursts;
        }
      }
    }
    printf("bits %zu single %lu double %lu burst %lu crc_passed_layout_failed %lu accepted %lu\n",
           bits, single, pairs, bursts, checker.codec_only, checker.accepted);
    failures += checker.accepted != 0;
  }
  return failures ? 1 : 0;
}

// ------------------------------------------------------------------------------------- controller

class StdoutOutput : public Output {
 public:
  uint16_t space() const override { return space_; }
  void write(const char* data, uint8_t length) override {
    printf("%lu OUT ", (unsigned long)now_ms);
    fwrite(data, 1, length, stdout);  // the frame ends in '\n'
  }
  uint16_t space_ = 1024;
  uint32_t now_ms = 0;
};

// Script lines: "at <ms>" polls every ms up to that time (pedals as last set), "rx <text>" feeds
// the bytes (with \n escapes) at the current time and polls once, as a pass of the loop does, "pedals <hex>" sets the pedal bits, "space <n>" the
// output room, "state" prints the joints and steps left.
int run_controller() {
  Controller controller(0x01);
  StdoutOutput out;
  uint8_t pedals = 0;
  controller.begin(0, out);
  char line[256];
  while (fgets(line, sizeof line, stdin)) {
    line[strcspn(line, "\n")] = 0;
    if (!strncmp(line, "at ", 3)) {
      const uint32_t until = (uint32_t)strtoul(line + 3, NULL, 10);
      // Poll every millisecond up to `until`, as the loop would.
      while (out.now_ms < until) {
        ++out.now_ms;
        controller.poll(out.now_ms, pedals, out);
      }
    } else if (!strncmp(line, "rx ", 3)) {
      for (const char* p = line + 3; *p; ++p) {
        char c = *p;
        if (c == '\\' && p[1] == 'n') { c = '\n'; ++p; }
        controller.on_byte((uint8_t)c, out.now_ms, out);
      }
      controller.poll(out.now_ms, pedals, out);  // the loop polls right after reading
    } else if (!strncmp(line, "pedals ", 7)) {
      pedals = (uint8_t)strtoul(line + 7, NULL, 16);
    } else if (!strncmp(line, "space ", 6)) {
      out.space_ = (uint16_t)strtoul(line + 6, NULL, 10);
    } else if (!strcmp(line, "state")) {
      const Joints& j = controller.joints();
      printf("%lu STATE %d %d %.6f %d left %u bad %u\n", (unsigned long)out.now_ms, j.base_crad,
             j.bottom_crad, j.top_rad, j.actuator_pos, controller.steps_left(),
             controller.bad_frames());
    } else if (line[0]) {
      fprintf(stderr, "unknown script line: %s\n", line);
      return 2;
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const char* command = argc > 1 ? argv[1] : "";
  const uint8_t body_max = (uint8_t)(argc > 2 ? atoi(argv[2]) : kHostBodyMax);
  if (!strcmp(command, "vectors")) return print_vectors();
  if (!strcmp(command, "parse")) return run_parse(body_max);
  if (!strcmp(command, "flipcheck")) return run_flipcheck(body_max);
  if (!strcmp(command, "controller")) return run_controller();
  fprintf(stderr, "usage: ibis_host vectors | parse [BODY_MAX] | flipcheck [BODY_MAX] | controller\n");
  return 2;
}
