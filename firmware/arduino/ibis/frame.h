// Frame codec of the IBIS protocol (docs/protocol.md): `$<body>*<CRC16 hex>\n`.
//
// Plain C++ for the AVR and the host. The parser takes bytes one at a time and reports a checked
// body or a dropped frame, so any chunking of the stream gives the same frames.
#ifndef IBIS_FRAME_H
#define IBIS_FRAME_H

#include <stddef.h>
#include <stdint.h>

namespace ibis {

// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR.
uint16_t crc16_ccitt_false(const uint8_t* data, size_t length, uint16_t crc = 0xFFFF);

const uint8_t kHostBodyMax = 32;  // the firmware's limit on host frame bodies

class FrameParser {
 public:
  enum Event : uint8_t {
    kNone,     // byte consumed, nothing complete
    kFrame,    // body() holds a body whose CRC matched
    kDropped,  // a frame was dropped (bad CRC, malformed, overlong, cut by a new '$')
  };

  // body_max: the longest body accepted; `buffer` must hold body_max bytes.
  FrameParser(char* buffer, uint8_t body_max);

  Event push(uint8_t byte);
  const char* body() const { return buffer_; }
  uint8_t body_length() const { return length_; }

 private:
  enum State : uint8_t { kIdle, kBody, kCrc, kCr, kSkip };
  Event drop();

  char* buffer_;
  uint8_t body_max_;
  uint8_t length_;
  uint8_t crc_digits_;
  uint16_t crc_;       // running CRC of the body so far
  uint16_t crc_read_;  // the CRC the frame carries
  State state_;
};

// Appends text to a fixed buffer; stops (and remembers) on overflow rather than writing past it.
class TextWriter {
 public:
  TextWriter(char* buffer, uint8_t capacity) : buffer_(buffer), capacity_(capacity), length_(0),
                                               overflow_(false) {}
  void put(char c);
  void str(const char* text);
  void u32(uint32_t value);
  void i32(int32_t value);
  // `value` scaled by 10^decimals and rounded half away from zero, written with that many decimals.
  void fixed(double value, uint8_t decimals);
  void hex(uint16_t value, uint8_t digits);
  uint8_t length() const { return length_; }
  bool overflow() const { return overflow_; }
  const char* data() const { return buffer_; }

 private:
  // `value` in decimal with at least `min_digits` digits, a '.' before the last `decimals`.
  void digits(uint32_t value, uint8_t min_digits, uint8_t decimals);

  char* buffer_;
  uint8_t capacity_;
  uint8_t length_;
  bool overflow_;
};

// Wraps `body` as a frame into `out`: `$`, body, `*`, 4 upper-case hex digits, `\n`.
// Returns the frame length, or 0 when it does not fit `capacity`.
uint8_t encode_frame(const char* body, uint8_t body_length, char* out, uint8_t capacity);

// A checked host frame's fields (docs/protocol.md, "Host -> firmware").
struct HostFrame {
  enum Type : uint8_t { kUnknown, kMove, kStop, kHeartbeat, kVersion, kSession };
  enum Reject : uint8_t { kNoReject, kRejectMove, kRejectSteps, kRejectFormat };
  Type type;
  bool has_seq;    // false: a C/S frame without a readable sequence number is dropped
  uint16_t seq;    // C/S: the sequence number; N: the session (1..65535)
  char move;
  uint8_t steps;
  Reject reject;
};

const uint8_t kStepsMax = 100;

HostFrame parse_host_frame(const char* body, uint8_t length);

}  // namespace ibis

#endif
