// Brake link protocol core: framing, CRC, parser and the board's logic.
// Plain C++ (no Arduino headers) so that it builds on the host for unit tests;
// the Python twins are firmware/brake/protocol.py and sim_plant/brake_emulator.py.
//
// Frame: 0xA5 | LEN | TYPE | SEQ | PAYLOAD[LEN] | CRC lo | CRC hi
// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over LEN..PAYLOAD. Times are u32 us.
#ifndef BRAKE_PROTOCOL_H
#define BRAKE_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

namespace brake {

const uint8_t START = 0xA5;
const uint8_t MAX_PAYLOAD = 8;
const uint8_t OVERHEAD = 6;
const uint8_t MAX_FRAME = OVERHEAD + MAX_PAYLOAD;
const uint8_t PROTOCOL_VERSION = 1;

enum MsgType : uint8_t {
  T_ENGAGE = 0x01, T_RELEASE = 0x02, T_PING = 0x03, T_CONFIG = 0x04, T_RESYNC = 0x05,
  T_READY = 0x81, T_ACK = 0x82, T_IN_PLACE = 0x83, T_HEARTBEAT = 0x84, T_NAK = 0x85, T_SYNCED = 0x86
};

enum NakReason : uint8_t { NAK_UNKNOWN_TYPE = 1, NAK_BAD_LENGTH = 2, NAK_BAD_VALUE = 3, NAK_BUSY = 4, NAK_STALE = 5 };

// Sequence window: commands (ENGAGE/RELEASE/CONFIG) and PINGs count 1..255 in two
// separate spaces. A SEQ 1..SEQ_WINDOW ahead of the last accepted one of its space is
// new; the same SEQ and type as the last command is a retry; anything else is stale
// (replayed, delayed, forged) and rejected. A stale RELEASE still releases.
// RESYNC (any SEQ, any state) is a reset of the link: brake released, the built-in
// geometry back, both windows start over; SYNCED (board_us u32, state u8, the last
// command's SEQ before u8, 0: none) answers it with the same SEQ.
const uint8_t SEQ_WINDOW = 127;
// 1: seq is ahead of ref within the window (or ref < 0: nothing accepted yet); 0: not
int seq_is_newer(uint8_t seq, int16_t ref);

enum StateBits : uint8_t { STATE_ENGAGED = 0x01, STATE_INSERTED = 0x02, STATE_MOVING = 0x04, STATE_HOST_LOST = 0x08 };

// Payload length required for a type, or -1 if the type is unknown.
int expected_length(uint8_t type);

uint16_t crc16_update(uint16_t crc, uint8_t byte);
uint16_t crc16(const uint8_t* data, size_t n);

// Writes one frame into out (cap bytes); returns its length or -1.
int encode_frame(uint8_t* out, size_t cap, uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t n);

void put_u32(uint8_t* p, uint32_t v);
uint32_t get_u32(const uint8_t* p);

// Byte-at-a-time receiver; on a bad length or CRC only the START byte is dropped
// and the rest rescanned, so a frame hidden in a false candidate is still found.
class FrameParser {
 public:
  FrameParser() { reset_counters(); n_ = 0; }
  void push(uint8_t byte);
  bool next_frame();  // true when type/seq/length/payload hold a new good frame
  void reset() { n_ = 0; }
  void reset_counters() { frames = crc_errors = length_errors = skipped_bytes = 0; }
  uint32_t errors() const { return crc_errors + length_errors; }

  uint8_t type = 0, seq = 0, length = 0;
  uint8_t payload[MAX_PAYLOAD] = {0};
  uint32_t frames, crc_errors, length_errors, skipped_bytes;

 private:
  void discard(uint8_t k);
  void shift(uint8_t k);
  uint8_t buf_[MAX_FRAME];
  uint8_t n_;
};

struct BoardConfig {
  uint8_t released_deg = 90;
  uint8_t engaged_deg = 150;
  uint8_t engage_travel_deg = 40;  // released -> block in the gap
  uint32_t us_per_deg = 3167;      // 0.19 s / 60 deg, unloaded
  uint32_t pulse_period_us = 20000;
  uint8_t fw_version = 1;
  // no frame from the host for this long while engaged: release on our own (0: never)
  uint32_t host_timeout_us = 500000;
};

typedef void (*ServoWriteFn)(uint8_t angle_deg, void* ctx);

// The sketch's logic. begin() at setup, receive_byte() for each byte read,
// update() every loop(); frames to send are read with read_output().
class BrakeBoard {
 public:
  explicit BrakeBoard(const BoardConfig& cfg, ServoWriteFn servo = 0, void* ctx = 0);
  void begin(uint32_t now_us);
  void receive_byte(uint8_t byte, uint32_t now_us);
  void update(uint32_t now_us);
  size_t read_output(uint8_t* dst, size_t cap);
  size_t output_pending() const { return out_n_; }

  int32_t position_mdeg(uint32_t now_us) const;
  bool inserted(int32_t pos_mdeg) const;
  uint8_t commanded() const { return commanded_; }
  const FrameParser& parser() const { return parser_; }
  uint32_t output_overflows = 0;  // HEARTBEAT / repeated answers dropped for lack of room
  uint32_t stale_frames = 0;      // frames rejected by the sequence window

 private:
  void handle(uint32_t now_us);
  void answer_ping(uint8_t seq, uint32_t now_us);
  void resync(uint8_t seq, uint32_t now_us);
  uint8_t state_bits(uint32_t now_us) const;
  bool emit(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t n, bool critical);
  bool emit_time(uint8_t type, uint8_t seq, uint8_t cmd, uint32_t t, bool critical);
  void flush_due(uint32_t now_us);
  void nak(uint8_t seq, uint8_t reason, uint8_t type);
  uint32_t start_move(uint8_t angle, uint32_t now_us);

  BoardConfig cfg_;
  BoardConfig built_in_;  // the geometry RESYNC restores (a CONFIG may have changed cfg_)
  ServoWriteFn servo_;
  void* ctx_;
  FrameParser parser_;
  uint32_t t_ref_ = 0, t0_ = 0, t_act_ = 0, t_ip_ = 0;
  int32_t p0_ = 0, target_ = 0;
  uint8_t commanded_ = 0;
  int16_t last_seq_ = -1;   // last applied command, for retries (-1: none)
  int16_t cmd_ref_ = -1;    // the command window: last applied command (-1: none)
  int16_t ping_seq_ = -1;   // the PING window: last answered PING (-1: none)
  uint8_t last_type_ = 0;
  // a NAK of a command waits here when the buffer is full (only the newest is kept)
  bool nak_due_ = false;
  uint8_t nak_seq_ = 0, nak_reason_ = 0, nak_type_ = 0;
  bool ack_due_ = false, ip_due_ = false, ack_sent_ = false, ip_sent_ = false;
  uint32_t last_rx_ = 0;
  bool host_lost_ = false;
  // ACK, IN_PLACE and a command's NAK are never lost: they wait (as flags) until the
  // buffer has room; HEARTBEATs and repeated answers use at most OUT_CAP - RESERVE so
  // that one of each critical frame always fits behind them
  static const size_t OUT_CAP = 128;
  static const size_t RESERVE = 2 * (OVERHEAD + 5) + OVERHEAD + 2;
  uint8_t out_[OUT_CAP];
  size_t out_n_ = 0;
};

}  // namespace brake

#endif
