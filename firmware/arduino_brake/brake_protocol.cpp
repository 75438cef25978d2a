// Brake link protocol core; see brake_protocol.h and README.md.
#include "brake_protocol.h"

#include <string.h>

namespace brake {

int expected_length(uint8_t type) {
  switch (type) {
    case T_ENGAGE: case T_RELEASE: case T_PING: case T_RESYNC: return 0;
    case T_CONFIG: return 3;
    case T_READY: return 6;
    case T_ACK: case T_IN_PLACE: return 5;
    case T_HEARTBEAT: return 7;
    case T_NAK: return 2;
    case T_SYNCED: return 6;
    default: return -1;
  }
}

uint16_t crc16_update(uint16_t crc, uint8_t byte) {
  crc ^= (uint16_t)byte << 8;
  for (uint8_t i = 0; i < 8; ++i) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  return crc;
}

uint16_t crc16(const uint8_t* data, size_t n) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < n; ++i) crc = crc16_update(crc, data[i]);
  return crc;
}

int encode_frame(uint8_t* out, size_t cap, uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t n) {
  size_t total = (size_t)n + OVERHEAD;
  if (n > MAX_PAYLOAD || cap < total) return -1;
  out[0] = START;
  out[1] = n;
  out[2] = type;
  out[3] = seq;
  for (uint8_t i = 0; i < n; ++i) out[4 + i] = payload[i];
  uint16_t crc = crc16(out + 1, 3 + n);
  out[4 + n] = (uint8_t)(crc & 0xFF);
  out[5 + n] = (uint8_t)(crc >> 8);
  return (int)total;
}

void put_u32(uint8_t* p, uint32_t v) {
  p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}

uint32_t get_u32(const uint8_t* p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

int seq_is_newer(uint8_t seq, int16_t ref) {
  if (seq == 0) return 0;  // 0 is READY's, never a host's
  if (ref < 0) return 1;
  // distance forward from ref in the cyclic space 1..255
  int fwd = ((int)seq - (int)ref + 255) % 255;
  return fwd >= 1 && fwd <= SEQ_WINDOW;
}

// ---- FrameParser ----------------------------------------------------------------

void FrameParser::push(uint8_t byte) {
  if (n_ >= MAX_FRAME) discard(1);  // next_frame() was not called: keep going
  buf_[n_++] = byte;
}

bool FrameParser::next_frame() {
  while (n_ > 0) {
    if (buf_[0] != START) { discard(1); continue; }
    if (n_ < 2) return false;
    uint8_t n = buf_[1];
    if (n > MAX_PAYLOAD) { ++length_errors; discard(1); continue; }
    uint8_t total = n + OVERHEAD;
    if (n_ < total) return false;
    uint16_t crc = crc16(buf_ + 1, 3 + n);
    if ((uint16_t)(buf_[4 + n] | (buf_[5 + n] << 8)) != crc) { ++crc_errors; discard(1); continue; }
    type = buf_[2];
    seq = buf_[3];
    length = n;
    memcpy(payload, buf_ + 4, n);
    ++frames;
    shift(total);
    return true;
  }
  return false;
}

void FrameParser::discard(uint8_t k) {
  uint8_t i = k;
  while (i < n_ && buf_[i] != START) ++i;
  skipped_bytes += i;
  shift(i);
}

void FrameParser::shift(uint8_t k) {
  if (k >= n_) { n_ = 0; return; }
  memmove(buf_, buf_ + k, n_ - k);
  n_ -= k;
}

// ---- BrakeBoard -----------------------------------------------------------------

static int32_t diff_u32(uint32_t a, uint32_t b) { return (int32_t)(a - b); }

BrakeBoard::BrakeBoard(const BoardConfig& cfg, ServoWriteFn servo, void* ctx)
    : cfg_(cfg), built_in_(cfg), servo_(servo), ctx_(ctx) {}

void BrakeBoard::begin(uint32_t now) {
  t_ref_ = now;
  p0_ = target_ = (int32_t)cfg_.released_deg * 1000;
  t0_ = now;
  commanded_ = 0;
  last_seq_ = cmd_ref_ = ping_seq_ = -1;
  last_type_ = 0;
  ack_due_ = ip_due_ = ack_sent_ = ip_sent_ = nak_due_ = false;
  last_rx_ = now;
  host_lost_ = false;
  parser_ = FrameParser();
  if (servo_) servo_(cfg_.released_deg, ctx_);
  uint8_t pl[6];
  pl[0] = PROTOCOL_VERSION;
  pl[1] = cfg_.fw_version;
  put_u32(pl + 2, now);
  emit(T_READY, 0, pl, 6, true);
}

void BrakeBoard::receive_byte(uint8_t byte, uint32_t now) {
  parser_.push(byte);
  while (parser_.next_frame()) handle(now);
}

void BrakeBoard::update(uint32_t now) {
  uint32_t elapsed = now - t_ref_;
  if (elapsed < 0x80000000UL) t_ref_ += (elapsed / cfg_.pulse_period_us) * cfg_.pulse_period_us;
  if (cfg_.host_timeout_us && diff_u32(now, last_rx_) > (int32_t)cfg_.host_timeout_us) {
    if (commanded_) {
      // the host fell silent (crashed, unplugged): release the flywheel on our own
      commanded_ = 0;
      host_lost_ = true;
      last_seq_ = -1;
      last_type_ = 0;
      ack_due_ = ip_due_ = ack_sent_ = ip_sent_ = false;
      if (servo_) servo_(cfg_.released_deg, ctx_);
      start_move(cfg_.released_deg, now);
    }
    // a host that comes back (or a new one) may count from anywhere
    cmd_ref_ = ping_seq_ = -1;
  }
  flush_due(now);
}

void BrakeBoard::flush_due(uint32_t now) {
  if (nak_due_) {
    uint8_t pl[2] = {nak_reason_, nak_type_};
    if (emit(T_NAK, nak_seq_, pl, 2, true)) nak_due_ = false;
  }
  if (ack_due_ && diff_u32(now, t_act_) >= 0 && emit_time(T_ACK, (uint8_t)last_seq_, last_type_, t_act_, true)) {
    ack_due_ = false;
    ack_sent_ = true;
  }
  if (ip_due_ && ack_sent_ && diff_u32(now, t_ip_) >= 0 &&
      emit_time(T_IN_PLACE, (uint8_t)last_seq_, last_type_, t_ip_, true)) {
    ip_due_ = false;
    ip_sent_ = true;
  }
}

size_t BrakeBoard::read_output(uint8_t* dst, size_t cap) {
  size_t k = out_n_ < cap ? out_n_ : cap;
  memcpy(dst, out_, k);
  memmove(out_, out_ + k, out_n_ - k);
  out_n_ -= k;
  return k;
}

int32_t BrakeBoard::position_mdeg(uint32_t now) const {
  int32_t dt = diff_u32(now, t0_);
  if (dt <= 0) return p0_;
  int32_t dist = target_ >= p0_ ? target_ - p0_ : p0_ - target_;
  // min(dt * 1000 / us_per_deg, dist) with a 32-bit division where it fits: a 64-bit
  // one costs the AVR thousands of cycles per call
  uint64_t full = (uint64_t)(uint32_t)dist * cfg_.us_per_deg;
  uint64_t num = (uint64_t)(uint32_t)dt * 1000u;
  int32_t moved;
  if (num >= full) moved = dist;
  else if (full <= 0xFFFFFFFFu) moved = (int32_t)((uint32_t)num / cfg_.us_per_deg);
  else moved = (int32_t)(num / cfg_.us_per_deg);
  return target_ >= p0_ ? p0_ + moved : p0_ - moved;
}

bool BrakeBoard::inserted(int32_t pos) const {
  int32_t sgn = cfg_.engaged_deg > cfg_.released_deg ? 1 : -1;
  return (pos - (int32_t)cfg_.released_deg * 1000) * sgn >= (int32_t)cfg_.engage_travel_deg * 1000;
}

bool BrakeBoard::emit(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t n, bool critical) {
  size_t limit = critical ? OUT_CAP : OUT_CAP - RESERVE;
  if (out_n_ + OVERHEAD + n > limit) {
    if (!critical) ++output_overflows;
    return false;
  }
  out_n_ += (size_t)encode_frame(out_ + out_n_, OUT_CAP - out_n_, type, seq, payload, n);
  return true;
}

bool BrakeBoard::emit_time(uint8_t type, uint8_t seq, uint8_t cmd, uint32_t t, bool critical) {
  uint8_t pl[5];
  pl[0] = cmd;
  put_u32(pl + 1, t);
  return emit(type, seq, pl, 5, critical);
}

void BrakeBoard::nak(uint8_t seq, uint8_t reason, uint8_t type) {
  uint8_t pl[2] = {reason, type};
  // the refusal of a command is a fault report: it waits for room (the newest one);
  // refusals of frames that were no command, or stale ones, may be dropped
  bool critical = (type == T_ENGAGE || type == T_RELEASE || type == T_CONFIG) && reason != NAK_STALE;
  if (emit(T_NAK, seq, pl, 2, critical) || !critical) return;
  nak_due_ = true;
  nak_seq_ = seq;
  nak_reason_ = reason;
  nak_type_ = type;
}

uint32_t BrakeBoard::start_move(uint8_t angle, uint32_t now) {
  // the Servo library latches the new width; it goes out with the next pulse
  uint32_t elapsed = now - t_ref_;
  uint32_t t_act = t_ref_ + (elapsed / cfg_.pulse_period_us + 1) * cfg_.pulse_period_us;
  p0_ = position_mdeg(t_act);
  t0_ = t_act;
  target_ = (int32_t)angle * 1000;
  return t_act;
}

uint8_t BrakeBoard::state_bits(uint32_t now) const {
  int32_t pos = position_mdeg(now);
  uint8_t state = commanded_ ? STATE_ENGAGED : 0;
  if (inserted(pos)) state |= STATE_INSERTED;
  if (pos != target_) state |= STATE_MOVING;
  if (host_lost_) state |= STATE_HOST_LOST;
  return state;
}

void BrakeBoard::answer_ping(uint8_t seq, uint32_t now) {
  if (!seq_is_newer(seq, ping_seq_)) { ++stale_frames; return; }  // replayed or delayed: no answer
  ping_seq_ = seq;
  last_rx_ = now;
  uint8_t pl[7];
  put_u32(pl, now);
  uint32_t e = parser_.errors();
  if (e > 0xFFFF) e = 0xFFFF;
  pl[4] = (uint8_t)e;
  pl[5] = (uint8_t)(e >> 8);
  pl[6] = state_bits(now);
  emit(T_HEARTBEAT, seq, pl, 7, false);
}

void BrakeBoard::resync(uint8_t seq, uint32_t now) {
  // a reset of the link, in any state: released, the built-in geometry back (a forged
  // CONFIG undone), both windows start over; the answer says what the window was
  last_rx_ = now;
  uint8_t before = cmd_ref_ > 0 ? (uint8_t)cmd_ref_ : 0;
  bool moved = cfg_.released_deg != built_in_.released_deg || cfg_.engaged_deg != built_in_.engaged_deg ||
               cfg_.engage_travel_deg != built_in_.engage_travel_deg;
  cfg_.released_deg = built_in_.released_deg;
  cfg_.engaged_deg = built_in_.engaged_deg;
  cfg_.engage_travel_deg = built_in_.engage_travel_deg;
  if (commanded_ || moved) {
    commanded_ = 0;
    if (servo_) servo_(cfg_.released_deg, ctx_);
    start_move(cfg_.released_deg, now);
  }
  last_seq_ = cmd_ref_ = ping_seq_ = -1;
  last_type_ = 0;
  ack_due_ = ip_due_ = ack_sent_ = ip_sent_ = false;
  uint8_t pl[6];
  put_u32(pl, now);
  pl[4] = state_bits(now);
  pl[5] = before;
  emit(T_SYNCED, seq, pl, 6, true);
}

void BrakeBoard::handle(uint32_t now) {
  const uint8_t t = parser_.type, seq = parser_.seq, n = parser_.length;
  if (t != T_ENGAGE && t != T_RELEASE && t != T_PING && t != T_CONFIG && t != T_RESYNC) {
    nak(seq, NAK_UNKNOWN_TYPE, t);
    return;
  }
  if ((int)n != expected_length(t)) { nak(seq, NAK_BAD_LENGTH, t); return; }
  if (t == T_PING) { answer_ping(seq, now); return; }
  if (t == T_RESYNC) { resync(seq, now); return; }
  if ((int16_t)seq == last_seq_ && t == last_type_) {
    // a retry of what we already have: repeat the answers, do not re-actuate
    last_rx_ = now;
    if (ack_sent_) ack_due_ = true;
    if (ip_sent_) ip_due_ = true;
    flush_due(now);
    return;
  }
  if (!seq_is_newer(seq, cmd_ref_)) {
    // replayed, delayed or forged: refused. Releasing is the safe direction, so a
    // stale RELEASE still releases (without moving the window or answering ACK)
    ++stale_frames;
    nak(seq, NAK_STALE, t);
    if (t == T_RELEASE && commanded_) {
      commanded_ = 0;
      ack_due_ = ip_due_ = false;
      if (servo_) servo_(cfg_.released_deg, ctx_);
      start_move(cfg_.released_deg, now);
    }
    return;
  }
  last_rx_ = now;
  int32_t pos_now = position_mdeg(now);
  uint8_t angle;
  if (t == T_CONFIG) {
    uint8_t rel = parser_.payload[0], eng = parser_.payload[1], trav = parser_.payload[2];
    int span = eng > rel ? eng - rel : rel - eng;
    if (rel > 180 || eng > 180 || rel == eng || trav == 0 || trav > span) { nak(seq, NAK_BAD_VALUE, t); return; }
    if (commanded_ || pos_now != target_) { nak(seq, NAK_BUSY, t); return; }
    cfg_.released_deg = rel;
    cfg_.engaged_deg = eng;
    cfg_.engage_travel_deg = trav;
    angle = rel;
  } else {
    commanded_ = t == T_ENGAGE ? 1 : 0;
    angle = commanded_ ? cfg_.engaged_deg : cfg_.released_deg;
  }
  last_seq_ = cmd_ref_ = seq;
  last_type_ = t;
  ack_sent_ = ip_sent_ = false;
  host_lost_ = false;
  if (servo_) servo_(angle, ctx_);
  uint32_t t_act = start_move(angle, now);
  int32_t p_act = p0_;
  t_act_ = t_act;
  ack_due_ = true;
  ip_due_ = t != T_CONFIG;
  if (ip_due_) {
    int32_t sgn = cfg_.engaged_deg > cfg_.released_deg ? 1 : -1;
    int32_t into = (p_act - (int32_t)cfg_.released_deg * 1000) * sgn - (int32_t)cfg_.engage_travel_deg * 1000;
    int32_t dist;
    if (t == T_ENGAGE) dist = into < 0 ? -into : 0;
    else dist = into >= 0 ? into + 1 : 0;
    uint64_t travel = (uint64_t)(uint32_t)dist * cfg_.us_per_deg + 999;  // ceil(dist * us_per_deg / 1000)
    t_ip_ = t_act + (travel <= 0xFFFFFFFFu ? (uint32_t)travel / 1000u : (uint32_t)(travel / 1000u));
  }
}

}  // namespace brake
