// Host-side driver of the firmware's plain C++ units, for the tests (tests/firmware/) and for
// regenerating firmware/vectors/ibis_kinematics.json. Built with `make -C firmware/arduino host`.
//
//   ibis_host vectors              the shared kinematics vectors, as JSON, on stdout
//   ibis_host parse [BODY_MAX]     stdin bytes through FrameParser: "FRAME <body>" / "DROP" lines
//   ibis_host flipcheck [BODY_MAX] each stdin line is a frame; every single and double bit flip and
//                                  every burst of up to 16 bits must be dropped; prints the counts
//   ibis_host controller           drives a Controller from a script on stdin (see run_controller)
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

// Feeds `frame` then a clean '\n' (so a frame whose own end was hit still ends) to a fresh parser;
// true when any frame was accepted.
bool accepts(const std::vector<uint8_t>& frame, char* buffer, uint8_t body_max) {
  FrameParser parser(buffer, body_max);
  bool accepted = false;
  for (size_t i = 0; i < frame.size(); ++i) accepted |= parser.push(frame[i]) == FrameParser::kFrame;
  accepted |= parser.push('\n') == FrameParser::kFrame;
  return accepted;
}

void flip(std::vector<uint8_t>& frame, size_t bit) { frame[bit / 8] ^= (uint8_t)(0x80 >> (bit % 8)); }

int run_flipcheck(uint8_t body_max) {
  std::vector<char> buffer(body_max);
  char line[512];
  int failures = 0;
  while (fgets(line, sizeof line, stdin)) {
    std::vector<uint8_t> frame(line, line + strlen(line));
    if (frame.empty()) continue;
    const size_t bits = frame.size() * 8;
    if (!accepts(frame, buffer.data(), body_max)) {
      printf("CLEAN-REJECTED %s", line);
      ++failures;
      continue;
    }
    unsigned long single = 0, pairs = 0, bursts = 0, accepted = 0;
    for (size_t a = 0; a < bits; ++a) {
      flip(frame, a);
      ++single;
      accepted += accepts(frame, buffer.data(), body_max);
      for (size_t b = a + 1; b < bits; ++b) {
        flip(frame, b);
        ++pairs;
        accepted += accepts(frame, buffer.data(), body_max);
        flip(frame, b);
      }
      flip(frame, a);
    }
    // A burst of length L (2..16) starts at bit a, ends at bit a+L-1 (both flipped) and flips any
    // subset of the L-2 bits between.
    for (size_t length = 3; length <= 16; ++length) {
      for (size_t a = 0; a + length <= bits; ++a) {
        const uint32_t inner = (uint32_t)1 << (length - 2);
        for (uint32_t mask = 0; mask < inner; ++mask) {
          flip(frame, a);
          flip(frame, a + length - 1);
          for (size_t k = 0; k < length - 2; ++k) if (mask & (1u << k)) flip(frame, a + 1 + k);
          ++bursts;
          accepted += accepts(frame, buffer.data(), body_max);
          flip(frame, a);
          flip(frame, a + length - 1);
          for (size_t k = 0; k < length - 2; ++k) if (mask & (1u << k)) flip(frame, a + 1 + k);
        }
      }
    }
    printf("bits %zu single %lu double %lu burst %lu accepted %lu\n", bits, single, pairs, bursts,
           accepted);
    failures += accepted != 0;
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

// Script lines: "at <ms>" polls at that time (pedals as last set), "rx <text>" feeds the bytes
// (with \n escapes) at the current time, "pedals <hex>" sets the pedal bits, "space <n>" the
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
