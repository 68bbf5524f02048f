#include "frame.h"

namespace ibis {

uint16_t crc16_ccitt_false(const uint8_t* data, size_t length, uint16_t crc) {
  // Byte-at-a-time form of the MSB-first polynomial 0x1021 (no table: flash and RAM are small).
  while (length--) {
    crc = (uint16_t)((crc >> 8) | (crc << 8));
    crc ^= *data++;
    crc ^= (uint8_t)(crc & 0xFF) >> 4;
    crc ^= (uint16_t)(crc << 12);
    crc ^= (uint16_t)((crc & 0xFF) << 5);
  }
  return crc;
}

namespace {

// Upper case only: a single flipped bit (0x20) turns 'A' into 'a'.
int8_t hex_value(uint8_t c) {
  if (c >= '0' && c <= '9') return (int8_t)(c - '0');
  if (c >= 'A' && c <= 'F') return (int8_t)(c - 'A' + 10);
  return -1;
}

bool is_body_char(uint8_t c) { return c >= 0x20 && c <= 0x7E && c != '$' && c != '*'; }

}  // namespace

FrameParser::FrameParser(char* buffer, uint8_t body_max)
    : buffer_(buffer), body_max_(body_max), length_(0), crc_digits_(0), crc_(0xFFFF),
      crc_read_(0), state_(kIdle) {}

FrameParser::Event FrameParser::drop() {
  state_ = kSkip;
  return kDropped;
}

FrameParser::Event FrameParser::push(uint8_t byte) {
  if (byte == '$') {
    // A new frame always starts here; a partial one before it is dropped.
    const bool partial = state_ == kBody || state_ == kCrc || state_ == kCr;
    state_ = kBody;
    length_ = 0;
    crc_digits_ = 0;
    crc_ = 0xFFFF;
    crc_read_ = 0;
    return partial ? kDropped : kNone;
  }
  switch (state_) {
    case kIdle:
      return kNone;
    case kSkip:
      if (byte == '\n') state_ = kIdle;
      return kNone;
    case kBody:
      if (byte == '*') {
        state_ = kCrc;
        return kNone;
      }
      if (byte == '\n') {
        state_ = kIdle;
        return kDropped;
      }
      if (!is_body_char(byte) || length_ >= body_max_) return drop();
      buffer_[length_++] = (char)byte;
      crc_ = crc16_ccitt_false(&byte, 1, crc_);
      return kNone;
    case kCrc: {
      if (crc_digits_ == 4) {
        if (byte == '\r') {
          state_ = kCr;
          return kNone;
        }
        if (byte != '\n') return drop();
        state_ = kIdle;
        return crc_ == crc_read_ ? kFrame : kDropped;
      }
      const int8_t digit = hex_value(byte);
      if (digit < 0) {
        if (byte == '\n') {
          state_ = kIdle;
          return kDropped;
        }
        return drop();
      }
      crc_read_ = (uint16_t)((crc_read_ << 4) | (uint8_t)digit);
      ++crc_digits_;
      return kNone;
    }
    case kCr:
      if (byte != '\n') return drop();
      state_ = kIdle;
      return crc_ == crc_read_ ? kFrame : kDropped;
  }
  return kNone;
}

void TextWriter::put(char c) {
  if (length_ >= capacity_) {
    overflow_ = true;
    return;
  }
  buffer_[length_++] = c;
}

void TextWriter::str(const char* text) {
  while (*text) put(*text++);
}

namespace {

const uint32_t kPowersOfTen[10] = {1000000000u, 100000000u, 10000000u, 1000000u, 100000u,
                                   10000u,      1000u,      100u,      10u,      1u};

}  // namespace

// Digits by subtracting powers of ten: the AVR has no divider, and a 32-bit division costs about
// 600 cycles, which made a telemetry frame take longer than 64 received bytes (5.5 ms).
void TextWriter::digits(uint32_t value, uint8_t min_digits, uint8_t decimals) {
  bool started = false;
  for (uint8_t i = 0; i < 10; ++i) {
    const uint8_t position = (uint8_t)(9 - i);  // digits to the right of this one
    char digit = '0';
    while (value >= kPowersOfTen[i]) {
      value -= kPowersOfTen[i];
      ++digit;
    }
    started |= digit != '0' || position < min_digits;
    if (!started) continue;
    if (decimals && position + 1 == decimals) put('.');
    put(digit);
  }
}

void TextWriter::u32(uint32_t value) { digits(value, 1, 0); }

void TextWriter::i32(int32_t value) {
  if (value < 0) {
    put('-');
    u32((uint32_t)(-(value + 1)) + 1u);
  } else {
    u32((uint32_t)value);
  }
}

void TextWriter::fixed(double value, uint8_t decimals) {
  double scale = 1;
  for (uint8_t i = 0; i < decimals; ++i) scale *= 10;
  const bool negative = value < 0;
  const double magnitude = (negative ? -value : value) * scale + 0.5;
  const uint32_t scaled = magnitude > 4.0e9 ? 4000000000u : (uint32_t)magnitude;
  if (negative && scaled != 0) put('-');  // no "-0.0000"
  digits(scaled, (uint8_t)(decimals + 1), decimals);
}

void TextWriter::hex(uint16_t value, uint8_t digits) {
  static const char kDigits[] = "0123456789ABCDEF";
  while (digits--) put(kDigits[(value >> (4 * digits)) & 0xF]);
}

uint8_t encode_frame(const char* body, uint8_t body_length, char* out, uint8_t capacity) {
  const uint16_t total = (uint16_t)body_length + 7;  // '$' '*' 4 hex '\n'
  if (total > capacity) return 0;
  TextWriter writer(out, capacity);
  writer.put('$');
  for (uint8_t i = 0; i < body_length; ++i) writer.put(body[i]);
  writer.put('*');
  writer.hex(crc16_ccitt_false(reinterpret_cast<const uint8_t*>(body), body_length), 4);
  writer.put('\n');
  return writer.length();
}

namespace {

// Reads a decimal field of 1..max_digits digits ending at ',' or the end; advances *pos past it.
bool read_decimal(const char* body, uint8_t length, uint8_t* pos, uint8_t max_digits,
                  uint32_t* value) {
  uint8_t i = *pos;
  uint32_t v = 0;
  uint8_t digits = 0;
  while (i < length && body[i] != ',') {
    const char c = body[i];
    if (c < '0' || c > '9' || digits == max_digits) return false;
    v = v * 10 + (uint32_t)(c - '0');
    ++digits;
    ++i;
  }
  if (digits == 0) return false;
  *pos = i;
  *value = v;
  return true;
}

uint8_t field_count(const char* body, uint8_t length) {
  uint8_t count = 1;
  for (uint8_t i = 0; i < length; ++i) count += body[i] == ',';
  return count;
}

}  // namespace

HostFrame parse_host_frame(const char* body, uint8_t length) {
  HostFrame frame;
  frame.type = HostFrame::kUnknown;
  frame.has_seq = false;
  frame.seq = 0;
  frame.move = 0;
  frame.steps = 0;
  frame.reject = HostFrame::kNoReject;
  if (length == 0) return frame;
  const uint8_t fields = field_count(body, length);
  const bool bare = length == 1;  // the type letter alone
  switch (body[0]) {
    case 'H':
      if (bare) frame.type = HostFrame::kHeartbeat;
      return frame;
    case 'V':
      if (bare) frame.type = HostFrame::kVersion;
      return frame;
    case 'N': {
      // N,<session>: a new host session, 1..65535; anything else is dropped.
      uint8_t pos = 2;
      uint32_t value;
      if (length >= 3 && body[1] == ',' && read_decimal(body, length, &pos, 5, &value) && pos == length &&
          value >= 1 && value <= 0xFFFF) {
        frame.type = HostFrame::kSession;
        frame.seq = (uint16_t)value;
      }
      return frame;
    }
    case 'C': frame.type = HostFrame::kMove; break;
    case 'S': frame.type = HostFrame::kStop; break;
    default: return frame;
  }
  if (length < 3 || body[1] != ',') return frame;  // no sequence number: dropped
  uint8_t pos = 2;
  uint32_t value;
  if (!read_decimal(body, length, &pos, 5, &value) || value > 0xFFFF) return frame;
  frame.has_seq = true;
  frame.seq = (uint16_t)value;
  if (frame.type == HostFrame::kStop) {
    if (fields != 2) frame.reject = HostFrame::kRejectFormat;
    return frame;
  }
  if (fields != 4) {
    frame.reject = HostFrame::kRejectFormat;
    return frame;
  }
  ++pos;  // the ',' after seq
  if (pos + 1 >= length || body[pos + 1] != ',') {
    frame.reject = HostFrame::kRejectMove;  // the move field is not a single letter
    return frame;
  }
  frame.move = body[pos];
  pos += 2;
  const bool steps_ok = read_decimal(body, length, &pos, 3, &value) && pos == length &&
                        value >= 1 && value <= kStepsMax;
  const bool move_ok = frame.move == 'I' || frame.move == 'O' || frame.move == 'U' ||
                       frame.move == 'D' || frame.move == 'L' || frame.move == 'R';
  if (!move_ok) {
    frame.move = 0;
    frame.reject = HostFrame::kRejectMove;
  } else if (!steps_ok) {
    frame.reject = HostFrame::kRejectSteps;
  } else {
    frame.steps = (uint8_t)value;
  }
  return frame;
}

}  // namespace ibis
