// Fuzz driver for the brake link's C++ core (firmware/arduino_brake), built by
// tests/fuzz/cpp.py with -fsanitize=address,undefined. It uses only the core's public
// API: FrameParser and BrakeBoard.
//
// stdin: records, each a little-endian u32 length and that many bytes (host -> board).
// For each record it prints the frames FrameParser finds ("F type seq payload-hex"),
// then feeds the same bytes to a BrakeBoard (100 us per byte, update() after each),
// re-parses everything the board sent and prints
// "R <frames> <crc_errors> <length_errors> <board-output-bytes> <bad-output-frames> <servo-angle-out-of-range>".
#include <stdio.h>
#include <stdint.h>

#include "brake_protocol.h"

static int g_bad_angle = 0;

static void servo(uint8_t angle_deg, void* ctx) {
  (void)ctx;
  if (angle_deg > 180) g_bad_angle++;
}

static bool read_exact(uint8_t* p, size_t n) {
  return fread(p, 1, n, stdin) == n;
}

int main() {
  static uint8_t data[1 << 16];
  uint8_t hdr[4];
  while (read_exact(hdr, 4)) {
    uint32_t n = hdr[0] | (hdr[1] << 8) | (hdr[2] << 16) | ((uint32_t)hdr[3] << 24);
    if (n > sizeof(data) || !read_exact(data, n)) return 2;
    brake::FrameParser p;
    for (uint32_t i = 0; i < n; i++) {
      p.push(data[i]);
      while (p.next_frame()) {
        printf("F %u %u ", p.type, p.seq);
        for (uint8_t k = 0; k < p.length; k++) printf("%02x", p.payload[k]);
        printf("\n");
      }
    }
    brake::BoardConfig cfg;
    g_bad_angle = 0;
    brake::BrakeBoard board(cfg, servo, 0);
    brake::FrameParser out;
    uint8_t buf[64];
    uint32_t now = 0, sent = 0, out_frames = 0;
    board.begin(now);
    for (uint32_t i = 0; i < n + 2000; i++) {  // then 0.2 s more: timers, in-place, heartbeats
      if (i < n) board.receive_byte(data[i], now);
      board.update(now);
      size_t k;
      while ((k = board.read_output(buf, sizeof(buf))) > 0) {
        sent += k;
        for (size_t j = 0; j < k; j++) {
          out.push(buf[j]);
          while (out.next_frame()) out_frames++;
        }
      }
      now += 100;
    }
    printf("R %u %u %u %u %u %d\n", p.frames, p.crc_errors, p.length_errors, sent,
           out.crc_errors + out.length_errors, g_bad_angle);
    (void)out_frames;
  }
  return 0;
}
