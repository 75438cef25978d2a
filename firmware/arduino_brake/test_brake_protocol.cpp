// Host unit test of the brake protocol core against tests/vectors/brake_frames.json,
// plus a fuzz loop. Build and run (tests/test_brake_cpp.py does this):
//   g++ -std=c++11 -Wall -Wextra -fsanitize=address,undefined -o t test_brake_protocol.cpp brake_protocol.cpp
//   ./t ../../tests/vectors/brake_frames.json [fuzz_rounds]
// Host only: the Arduino build compiles every .cpp in the sketch folder, so hide this.
#ifndef ARDUINO
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "brake_protocol.h"

using namespace brake;

// ---- a minimal JSON reader (objects, arrays, strings, integers, literals) --------
struct Json {
  enum Kind { NUL, NUM, STR, ARR, OBJ } kind = NUL;
  long long num = 0;
  std::string str;
  std::vector<Json> arr;
  std::map<std::string, Json> obj;
  const Json& operator[](const char* k) const {
    static Json none;
    auto it = obj.find(k);
    return it == obj.end() ? none : it->second;
  }
};

struct Reader {
  const std::string& s;
  size_t i = 0;
  explicit Reader(const std::string& text) : s(text) {}
  void ws() { while (i < s.size() && strchr(" \t\r\n", s[i])) ++i; }
  [[noreturn]] void fail(const char* what) {
    fprintf(stderr, "JSON error at %zu: %s\n", i, what);
    exit(2);
  }
  std::string string() {
    if (s[i] != '"') fail("expected string");
    std::string out;
    for (++i; i < s.size() && s[i] != '"'; ++i) {
      if (s[i] == '\\') { ++i; out += s[i] == 'n' ? '\n' : s[i]; } else out += s[i];
    }
    ++i;
    return out;
  }
  Json value() {
    ws();
    Json v;
    if (i >= s.size()) fail("unexpected end");
    char c = s[i];
    if (c == '{') {
      v.kind = Json::OBJ;
      ++i; ws();
      if (s[i] == '}') { ++i; return v; }
      for (;;) {
        ws(); std::string k = string(); ws();
        if (s[i++] != ':') fail("expected :");
        v.obj[k] = value(); ws();
        if (s[i] == ',') { ++i; continue; }
        if (s[i++] != '}') fail("expected }");
        return v;
      }
    }
    if (c == '[') {
      v.kind = Json::ARR;
      ++i; ws();
      if (s[i] == ']') { ++i; return v; }
      for (;;) {
        v.arr.push_back(value()); ws();
        if (s[i] == ',') { ++i; continue; }
        if (s[i++] != ']') fail("expected ]");
        return v;
      }
    }
    if (c == '"') { v.kind = Json::STR; v.str = string(); return v; }
    if (c == '-' || (c >= '0' && c <= '9')) {
      v.kind = Json::NUM;
      char* end = 0;
      v.num = strtoll(s.c_str() + i, &end, 10);
      i = end - s.c_str();
      return v;
    }
    for (const char* lit : {"true", "false", "null"}) {
      if (s.compare(i, strlen(lit), lit) == 0) { i += strlen(lit); v.kind = Json::NUM; v.num = lit[0] == 't'; return v; }
    }
    fail("unexpected character");
  }
};

static std::vector<uint8_t> unhex(const std::string& h) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < h.size(); i += 2) out.push_back((uint8_t)strtoul(h.substr(i, 2).c_str(), 0, 16));
  return out;
}

static std::string hex(const uint8_t* p, size_t n) {
  std::string out;
  char b[3];
  for (size_t i = 0; i < n; ++i) { snprintf(b, sizeof b, "%02x", p[i]); out += b; }
  return out;
}

static int failures = 0, checks = 0;
#define CHECK(cond, ...)                                          \
  do {                                                            \
    ++checks;                                                     \
    if (!(cond)) {                                                \
      ++failures;                                                 \
      fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);        \
      fprintf(stderr, __VA_ARGS__);                               \
      fprintf(stderr, "\n");                                      \
    }                                                             \
  } while (0)

// ---- the vector tests ---------------------------------------------------------------

static void test_crc(const Json& doc) {
  for (const Json& v : doc["crc"].arr) {
    std::vector<uint8_t> d = unhex(v["data_hex"].str);
    uint16_t got = crc16(d.data(), d.size());
    CHECK(got == (uint16_t)v["crc"].num, "crc(%s) = %04x, want %04llx", v["data_hex"].str.c_str(), got, v["crc"].num);
  }
}

static void test_frames(const Json& doc) {
  for (const Json& v : doc["frames"].arr) {
    std::vector<uint8_t> pl = unhex(v["payload_hex"].str);
    uint8_t out[MAX_FRAME];
    int n = encode_frame(out, sizeof out, (uint8_t)v["type"].num, (uint8_t)v["seq"].num, pl.data(), (uint8_t)pl.size());
    CHECK(n > 0 && hex(out, n) == v["frame_hex"].str, "encode %s: %s", v["name"].str.c_str(), n > 0 ? hex(out, n).c_str() : "-1");
    FrameParser p;
    std::vector<uint8_t> f = unhex(v["frame_hex"].str);
    int found = 0;
    for (uint8_t b : f) {
      p.push(b);
      while (p.next_frame()) {
        ++found;
        CHECK(p.type == v["type"].num && p.seq == v["seq"].num && hex(p.payload, p.length) == v["payload_hex"].str,
              "decode %s", v["name"].str.c_str());
      }
    }
    CHECK(found == 1, "decode %s: %d frames", v["name"].str.c_str(), found);
  }
  uint8_t small[8];
  CHECK(encode_frame(small, sizeof small, T_PING, 1, small, 3) == -1, "encode into a short buffer must refuse");
  CHECK(encode_frame(small, sizeof small, T_PING, 1, small, 9) == -1, "oversized payload must refuse");
}

static void test_streams(const Json& doc) {
  for (const Json& v : doc["streams"].arr) {
    FrameParser p;
    std::vector<uint8_t> s = unhex(v["stream_hex"].str);
    size_t k = 0;
    for (uint8_t b : s) {
      p.push(b);
      while (p.next_frame()) {
        const Json& want = v["frames"].arr.size() > k ? v["frames"].arr[k] : Json();
        CHECK(p.type == want["type"].num && p.seq == want["seq"].num && hex(p.payload, p.length) == want["payload_hex"].str,
              "stream %s frame %zu", v["name"].str.c_str(), k);
        ++k;
      }
    }
    const char* name = v["name"].str.c_str();
    CHECK(k == v["frames"].arr.size(), "stream %s: %zu frames, want %zu", name, k, v["frames"].arr.size());
    CHECK(p.crc_errors == (uint32_t)v["crc_errors"].num, "stream %s: crc_errors %u", name, (unsigned)p.crc_errors);
    CHECK(p.length_errors == (uint32_t)v["length_errors"].num, "stream %s: length_errors %u", name, (unsigned)p.length_errors);
    CHECK(p.skipped_bytes == (uint32_t)v["skipped_bytes"].num, "stream %s: skipped %u", name, (unsigned)p.skipped_bytes);
  }
}

struct ServoLog { std::vector<int> angles; };
static void log_servo(uint8_t angle, void* ctx) { static_cast<ServoLog*>(ctx)->angles.push_back(angle); }

static void test_boards(const Json& doc) {
  for (const Json& v : doc["boards"].arr) {
    const Json& c = v["config"];
    BoardConfig cfg;
    cfg.released_deg = (uint8_t)c["released_deg"].num;
    cfg.engaged_deg = (uint8_t)c["engaged_deg"].num;
    cfg.engage_travel_deg = (uint8_t)c["engage_travel_deg"].num;
    cfg.us_per_deg = (uint32_t)c["us_per_deg"].num;
    cfg.pulse_period_us = (uint32_t)c["pulse_period_us"].num;
    ServoLog log;
    BrakeBoard board(cfg, log_servo, &log);
    board.begin((uint32_t)v["boot_us"].num);
    std::string out;
    uint8_t buf[32];
    for (const Json& st : v["steps"].arr) {
      uint32_t t = (uint32_t)st["t_us"].num;
      if (!st["receive_first"].num) board.update(t);  // 1: bytes before the update, as loop() can
      for (uint8_t b : unhex(st["rx_hex"].str)) board.receive_byte(b, t);
      board.update(t);
      size_t n;
      while ((n = board.read_output(buf, sizeof buf)) > 0) out += hex(buf, n);
    }
    CHECK(out == v["expected_hex"].str, "board %s:\n got  %s\n want %s", v["name"].str.c_str(), out.c_str(),
          v["expected_hex"].str.c_str());
    const std::vector<Json>& writes = v["servo_writes"].arr;
    bool same = writes.size() == log.angles.size();
    for (size_t i = 0; same && i < writes.size(); ++i) same = writes[i].arr[1].num == log.angles[i];
    CHECK(same, "board %s: servo writes differ (%zu vs %zu)", v["name"].str.c_str(), log.angles.size(), writes.size());
  }
}

// ---- a burst that fills the output buffer: ACK / IN_PLACE / a command's NAK survive ---
static void test_burst() {
  BoardConfig cfg;
  BrakeBoard board(cfg);
  board.begin(0);
  uint8_t f[MAX_FRAME], out[256];
  size_t got = 0;
  uint32_t t = 1000;
  auto send = [&](uint8_t type, uint8_t seq, const uint8_t* pl, uint8_t n) {
    int len = encode_frame(f, sizeof f, type, seq, pl, n);
    for (int i = 0; i < len; ++i) board.receive_byte(f[i], t);
  };
  send(T_ENGAGE, 1, 0, 0);
  uint8_t cfgpl[3] = {90, 150, 40};
  int acks = 0, ips = 0, naks = 0;
  uint8_t ping = 0;
  FrameParser p;
  for (t = 1000; t < 400000; t += 1000) {
    // pings arrive faster than their heartbeats can leave: the buffer stays full
    if (t < 300000)
      for (int k = 0; k < 3; ++k) { ping = ping == 255 ? 1 : ping + 1; send(T_PING, ping, 0, 0); }
    if (t == 50000) send(T_CONFIG, 2, cfgpl, 3);  // refused (busy): its NAK must wait, not vanish
    board.update(t);
    size_t n = board.read_output(out, 16);  // a slow line: 16 bytes per ms
    got += n;
    for (size_t i = 0; i < n; ++i) {
      p.push(out[i]);
      while (p.next_frame()) {
        acks += p.type == T_ACK && p.seq == 1;
        ips += p.type == T_IN_PLACE && p.seq == 1;
        naks += p.type == T_NAK && p.seq == 2 && p.payload[0] == NAK_BUSY;
      }
    }
  }
  CHECK(acks == 1 && ips == 1 && naks == 1, "burst: ACK %d IN_PLACE %d NAK %d (want 1 each)", acks, ips, naks);
  CHECK(board.output_overflows > 0, "burst: the buffer never filled (%u overflows)", (unsigned)board.output_overflows);
}

// ---- fuzz: random bytes never crash, frames in garbage are still found -------------
static uint32_t rng = 12345;
static uint32_t next_rand() { rng = rng * 1103515245u + 12345u; return rng >> 8; }

static void fuzz(long rounds) {
  FrameParser p;
  BoardConfig cfg;
  BrakeBoard board(cfg);
  board.begin(0);
  uint8_t sink[64];
  long found = 0, planted = 0;
  for (long r = 0; r < rounds; ++r) {
    uint8_t garbage = next_rand() % 24;
    for (uint8_t g = 0; g < garbage; ++g) {
      uint8_t b = (next_rand() % 4 == 0) ? START : (uint8_t)next_rand();
      p.push(b);
      while (p.next_frame()) {}
      board.receive_byte(b, (uint32_t)r * 1000);
    }
    // flush any false candidate, then plant a good frame
    for (int z = 0; z < MAX_FRAME; ++z) { p.push(0); while (p.next_frame()) {} }
    uint8_t pl[MAX_PAYLOAD], f[MAX_FRAME];
    uint8_t n = next_rand() % (MAX_PAYLOAD + 1);
    for (uint8_t i = 0; i < n; ++i) pl[i] = (uint8_t)next_rand();
    uint8_t seq = (uint8_t)next_rand();
    int len = encode_frame(f, sizeof f, 0x42, seq, pl, n);
    ++planted;
    for (int i = 0; i < len; ++i) {
      p.push(f[i]);
      while (p.next_frame()) if (p.type == 0x42 && p.seq == seq && p.length == n && memcmp(p.payload, pl, n) == 0) ++found;
      board.receive_byte(f[i], (uint32_t)r * 1000);
    }
    board.update((uint32_t)r * 1000);
    while (board.read_output(sink, sizeof sink)) {}
  }
  CHECK(found == planted, "fuzz: found %ld of %ld planted frames", found, planted);
  printf("fuzz: %ld rounds, %ld planted frames found, %u crc errors, %u length errors\n", rounds, found,
         (unsigned)p.crc_errors, (unsigned)p.length_errors);
}

int main(int argc, char** argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s tests/vectors/brake_frames.json [fuzz_rounds]\n", argv[0]);
    return 2;
  }
  std::ifstream f(argv[1]);
  if (!f) { fprintf(stderr, "cannot open %s\n", argv[1]); return 2; }
  std::stringstream ss;
  ss << f.rdbuf();
  std::string text = ss.str();
  Reader r(text);
  Json doc = r.value();
  test_crc(doc);
  test_frames(doc);
  test_streams(doc);
  test_boards(doc);
  test_burst();
  fuzz(argc > 2 ? atol(argv[2]) : 50000);
  printf("%d checks, %d failures\n", checks, failures);
  return failures ? 1 : 0;
}

#endif  // ARDUINO
