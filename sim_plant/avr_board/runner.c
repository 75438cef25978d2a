/* The brake board's real firmware image, instruction by instruction, in simavr.
 *
 * Built by scripts/setup (gcc ... -lsimavr -lelf) into build/avr_board_runner; driven
 * by sim_plant/avr_board/board.py over its stdin/stdout. Two modes:
 *
 * lock-step (default): text lines on stdin, answers on stdout, simulated time only.
 *   I <cycle> <hex>   bytes from the host; the first enters UART0's receiver at
 *                     <cycle> (or one byte time after the previous byte), the rest one
 *                     byte time apart, as on a 115200 baud line
 *   R <cycle>         run until the AVR's cycle counter reaches <cycle>, then report:
 *                       O <cycle> <hex>            a byte the firmware wrote to UDR0
 *                       P <cycle> <ocr1a> <start>  an OCR1A write (Timer1 PWM0 IRQ): the
 *                                                  high time is ocr1a + 1 timer ticks from
 *                                                  the period starting at <start> (-1: the
 *                                                  timer was not running yet)
 *                       D <cycle>                  done
 *   Q                 quit
 * pty (--pty [--boot-ms MS]): a pseudo-terminal stands in for the Uno's USB serial
 *   port; the AVR runs paced to the wall clock; each open of the port resets it (DTR),
 *   with MS (200) in the bootloader first; the slave's path is the first stdout line
 *   ("PTY <path>"), then "RESET <cycle>" at each open and P lines as above as the servo
 *   is written. Ends at EOF on stdin.
 *
 * Errors go to stderr with exit status 2 (bad arguments, unreadable ELF, unknown MCU)
 * or 3 (the simulated firmware crashed or stopped); "E <cycle> <what>" on stdout too.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_timer.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_io.h>
#include <simavr/sim_irq.h>
#include <simavr/sim_regbit.h>

#define QCAP 8192

static avr_t* avr;
static avr_timer_t* timer1;
static avr_irq_t* uart_in;
static uint64_t cycles_per_byte;
static FILE* out;
static int pty_master = -1;

/* host -> board bytes waiting for their cycle */
static struct { uint64_t cycle; uint8_t byte; } q[QCAP];
static unsigned q_head, q_n;
static uint64_t q_last;  /* cycle of the last byte queued */

static void die(int code, const char* fmt, const char* arg) {
  fprintf(stderr, "avr_board_runner: ");
  fprintf(stderr, fmt, arg);
  fprintf(stderr, "\n");
  if (code == 3 && out) {
    fprintf(out, "E %llu ", (unsigned long long)(avr ? avr->cycle : 0));
    fprintf(out, fmt, arg);
    fprintf(out, "\n");
    fflush(out);
  }
  exit(code);
}

static void on_uart_out(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)param;
  if (pty_master >= 0) {
    uint8_t b = (uint8_t)value;
    if (write(pty_master, &b, 1) < 0 && errno != EAGAIN && errno != EIO) die(3, "pty write: %s", strerror(errno));
    return;
  }
  fprintf(out, "O %llu %02x\n", (unsigned long long)avr->cycle, value & 0xFF);
}

static void on_ocr1a(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)param;
  long long start = -1;
  /* a width written while the timer is stopped goes out when it starts: -1 */
  int running = timer1 && avr_regbit_get_array(avr, timer1->cs, ARRAY_SIZE(timer1->cs)) != 0;
  if (running && timer1->tov_cycles) {
    /* OCR1A is double-buffered in fast PWM: it takes effect at the next BOTTOM */
    uint64_t k = (avr->cycle - timer1->tov_base) / timer1->tov_cycles + 1;
    start = (long long)(timer1->tov_base + k * timer1->tov_cycles);
  }
  fprintf(out, "P %llu %u %lld\n", (unsigned long long)avr->cycle, value, start);
  if (pty_master >= 0) fflush(out);
}

static void no_sleep(avr_t* a, avr_cycle_count_t how_long) { (void)a; (void)how_long; }

static void queue_bytes(uint64_t cycle, const char* hex) {
  for (const char* p = hex; p[0] && p[1]; p += 2) {
    unsigned v;
    if (sscanf(p, "%2x", &v) != 1) die(2, "bad hex in input line: %s", hex);
    if (q_n == QCAP) die(2, "%s", "input queue full (the host sent more than 8 KB ahead)");
    uint64_t at = cycle;
    if (q_n > 0 || q_last) {
      if (at < q_last + cycles_per_byte) at = q_last + cycles_per_byte;
    }
    q[(q_head + q_n) % QCAP].cycle = at;
    q[(q_head + q_n) % QCAP].byte = (uint8_t)v;
    q_n++;
    q_last = at;
  }
}

static void run_until(uint64_t target) {
  while (avr->cycle < target) {
    while (q_n && q[q_head].cycle <= avr->cycle) {
      avr_raise_irq(uart_in, q[q_head].byte);
      q_head = (q_head + 1) % QCAP;
      q_n--;
    }
    int st = avr_run(avr);
    if (st == cpu_Done) die(3, "%s", "the firmware stopped (cpu_Done: it left main or hit sleep with interrupts off)");
    if (st == cpu_Crashed) die(3, "%s", "the firmware crashed (cpu_Crashed)");
  }
}

static uint64_t wall_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static void uart_raw(void) {
  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
}

/* Opening the port resets an Uno (DTR): the AVR restarts from its reset vector after
 * boot_ms in the bootloader, which swallows what the host sends meanwhile. */
static void serve_pty(unsigned boot_ms) {
  pty_master = posix_openpt(O_RDWR | O_NOCTTY);
  if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) die(2, "no pty: %s", strerror(errno));
  /* open and close the slave once: from then on a read on the master fails with EIO
   * while no one has the slave open, which is how a host's open is seen */
  int slave = open(ptsname(pty_master), O_RDWR | O_NOCTTY);
  if (slave >= 0) close(slave);
  fcntl(pty_master, F_SETFL, O_NONBLOCK);
  fprintf(out, "PTY %s\n", ptsname(pty_master));
  fflush(out);
  uint64_t t0 = wall_ns(), c0 = avr->cycle, boot_until = 0;
  int host_open = 0, booting = 0, hup = 0;
  const uint64_t chunk = avr->frequency / 10000;  /* 100 us of simulated time */
  for (;;) {
    uint8_t buf[256];
    ssize_t n = read(pty_master, buf, sizeof buf);
    /* closed only after 2 ms of EIO: a port being opened and configured flickers */
    hup = (n < 0 && errno == EIO) ? hup + 1 : 0;
    int is_open = host_open ? hup < 20 : hup == 0;
    if (is_open && !host_open) {
      avr_reset(avr);
      uart_raw();
      q_n = 0;
      q_last = 0;
      booting = 1;
      boot_until = wall_ns() + (uint64_t)boot_ms * 1000000ull;
      fprintf(out, "RESET %llu\n", (unsigned long long)avr->cycle);
      fflush(out);
    }
    host_open = is_open;
    struct pollfd pf = {0, POLLIN, 0};
    if (poll(&pf, 1, 0) > 0) {
      char line[64];
      if (!fgets(line, sizeof line, stdin)) return;  /* our owner closed stdin: done */
    }
    if (booting) {
      if (wall_ns() < boot_until) {
        struct timespec ts = {0, 100000};
        nanosleep(&ts, 0);
        continue;
      }
      booting = 0;
      t0 = wall_ns();
      c0 = avr->cycle;
    }
    if (n > 0) {
      char hex[2 * sizeof buf + 1];
      for (ssize_t i = 0; i < n; ++i) sprintf(hex + 2 * i, "%02x", buf[i]);
      queue_bytes(avr->cycle, hex);
    }
    if (!is_open) {  /* nobody listening: keep time, the board runs on */
      struct timespec ts = {0, 100000};
      nanosleep(&ts, 0);
    }
    run_until(avr->cycle + chunk);
    /* pace to the wall clock: never run ahead of it */
    uint64_t sim_ns = (avr->cycle - c0) * 1000000000ull / avr->frequency;
    uint64_t now = wall_ns() - t0;
    if (sim_ns > now) {
      struct timespec ts = {0, (long)(sim_ns - now)};
      nanosleep(&ts, 0);
    }
  }
}

int main(int argc, char** argv) {
  const char* elf = 0;
  const char* mcu = "atmega328p";
  uint32_t freq = 16000000, baud = 115200;
  int pty = 0;
  unsigned boot_ms = 200;
  out = stdout;
  for (int i = 1; i < argc; ++i) {
    if (!strcmp(argv[i], "--mcu") && i + 1 < argc) mcu = argv[++i];
    else if (!strcmp(argv[i], "--freq") && i + 1 < argc) freq = (uint32_t)strtoul(argv[++i], 0, 10);
    else if (!strcmp(argv[i], "--baud") && i + 1 < argc) baud = (uint32_t)strtoul(argv[++i], 0, 10);
    else if (!strcmp(argv[i], "--pty")) pty = 1;
    else if (!strcmp(argv[i], "--boot-ms") && i + 1 < argc) boot_ms = (unsigned)strtoul(argv[++i], 0, 10);
    else if (argv[i][0] == '-') die(2, "unknown option %s (usage: avr_board_runner ELF [--mcu M] [--freq HZ] [--baud B] [--pty])", argv[i]);
    else elf = argv[i];
  }
  if (!elf) die(2, "%s", "usage: avr_board_runner ELF [--mcu M] [--freq HZ] [--baud B] [--pty]");
  if (access(elf, R_OK) != 0) die(2, "cannot read the firmware image %s", elf);
  if (freq == 0 || baud == 0) die(2, "%s", "--freq and --baud must be positive");

  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf, &fw) != 0) die(2, "%s is not a readable AVR ELF image", elf);
  if (fw.mmcu[0] && strcmp(fw.mmcu, mcu) != 0) die(2, "the image names its MCU; it is not the one simulated here (%s)", fw.mmcu);
  avr = avr_make_mcu_by_name(mcu);
  if (!avr) die(2, "simavr knows no MCU named %s", mcu);
  avr_init(avr);
  fw.frequency = freq;
  avr_load_firmware(avr, &fw);
  avr->frequency = freq;
  avr->sleep = no_sleep;  /* lock-step: simulated sleep must not sleep for real */
  setvbuf(stdout, 0, _IOFBF, 1 << 16);

  uart_raw();
  uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, 0);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('1'), TIMER_IRQ_OUT_PWM0), on_ocr1a, 0);
  for (avr_io_t* io = avr->io_port; io; io = io->next) {
    if (io->irq_ioctl_get == AVR_IOCTL_TIMER_GETIRQ('1')) timer1 = (avr_timer_t*)io;  /* io is its first member */
  }
  cycles_per_byte = ((uint64_t)freq * 10 + baud / 2) / baud;  /* 8N1: 10 bits */

  if (pty) {
    serve_pty(boot_ms);
    return 0;
  }
  fprintf(out, "READY %llu %u\n", (unsigned long long)cycles_per_byte, freq);
  fflush(out);
  char line[8192];
  while (fgets(line, sizeof line, stdin)) {
    unsigned long long c;
    char hex[8192];
    if (line[0] == 'I' && sscanf(line + 1, "%llu %8191s", &c, hex) == 2) {
      queue_bytes(c, hex);
    } else if (line[0] == 'R' && sscanf(line + 1, "%llu", &c) == 1) {
      run_until(c);
      fprintf(out, "D %llu\n", (unsigned long long)avr->cycle);
      fflush(out);
    } else if (line[0] == 'Q') {
      break;
    } else {
      die(2, "bad command line: %s", line);
    }
  }
  return 0;
}
