/* Runs the real AVR firmware image in simavr: UART0 on a pseudo-terminal, pins to VCD, events
 * (UART bytes, PWM and DDR register writes) with cycle stamps to a log, loop-time statistics.
 *
 * Events log lines: 'cycle rx BYTE' (receive complete), 'cycle tx BYTE', 'cycle ocr CH VALUE',
 * 'cycle tccra TIMER VALUE' and 'cycle ddr PORT(ascii) VALUE' (new values), 'cycle reset
 * MCUSR', 'cycle hang PC', 'cycle pass CYCLES' (--log-passes).
 *
 *   harness [--vcd PATH] [--events PATH] [--summary PATH] [--duration-ms N]
 *           [--no-realtime] [--mcu NAME] [--freq HZ]
 *           [--hang-at-ms T --hang-pc ADDR [--hang-spin]] [--bootloader HEX]
 *           [--profile PATH [--profile-min-pass CYCLES]] [--log-passes CYCLES]
 *           [--stack-from ADDR] [--log-isrs] [--duty-log PATH] ELF
 *
 * --hang-at-ms/--hang-pc inject a hung main loop: at simulated time T the CPU jumps to ADDR
 * (e.g. avr-libc's _exit: cli, then a jump to itself), so only the hardware watchdog can
 * bring the board back. --hang-spin instead writes a jump-to-itself at ADDR first (e.g. the
 * firmware's loop()) and jumps there with interrupts as they were: the main loop hangs while
 * the interrupts keep running (the next reset puts the word back). Resets are logged as
 * 'reset' events.
 *
 * --inject PATH [--inject-period-us P] [--inject-at-ms T] feeds the UART from a file instead
 * of (beside) the pty, timed in simulated time so a loaded machine changes nothing: from T
 * (default 10 ms) one frame (the bytes up to and including the next 0x00) every P us, or,
 * with P = 0, the whole file back to back at the line rate. Bytes enter the UART's receive
 * FIFO only while it has room (its XON/XOFF), as a USB bridge would send them.
 *
 * --bootloader HEX loads an Intel-hex bootloader (e.g. Debian's stock stk500v2 image for the
 * Mega) beside the firmware and starts it, and every reset, at its first address, as the
 * BOOTRST fuse of a Mega does.
 *
 * --profile PATH counts the cycles spent at every instruction (exactly: the run loop steps
 * one instruction at a time) and writes 'pc cycles' lines (byte addresses; map them to
 * functions with avr-nm), to find where loop time goes; --profile-min-pass N keeps only the
 * cycles of main-loop passes of N cycles or more. --log-passes N logs 'cycle pass CYCLES' for
 * every pass of N cycles or more (the cycle is where the pass began).
 *
 * --trace FROM TO logs 'cycle pc ADDR CYCLES' for every instruction that starts in that cycle
 * range (to read one frame's path instruction by instruction).
 *
 * --stack-from ADDR paints RAM from ADDR (the end of the static data: avr-nm's _end)
 * to RAMEND before the run; the summary's stack_max_bytes is then the deepest the stack went.
 *
 * CPU accounting (in the summary, with --profile, --log-isrs or --trace: null otherwise, when
 * simavr runs batches of instructions per step for speed): cycles asleep (the firmware's SLEEP, which simavr
 * skips to the next timer event) and awake, and the cycles spent in each interrupt vector
 * (entry to reti). --log-isrs also logs 'cycle isr VECTOR CYCLES' for every interrupt
 * (cycle = entry), so a frame's share of the interrupt load can be counted, and 'cycle txq'
 * when the main line enables the UDRE interrupt (a frame queued for transmission).
 *
 * --duty-log PATH writes the applied duty of the five channels, decoded from the registers
 * (compare value, compare output connected, PWM port bit, IN1/IN2 pins), on every change:
 * 't_s,d0,d1,d2,d3,d4,faults' lines (signed PWM counts; faults is always 0, the harness
 * cannot see them), the format of the firmware emulator's --duty-log, after a first line
 * '# epoch_monotonic_ns N' (CLOCK_MONOTONIC at t_s = 0). t_s is the wall clock since that
 * epoch when the run is paced (when the change reached the outside world), else simulated time.
 *
 * First stdout line: the pty path (open it like a board's serial port). Everything simavr
 * prints afterwards goes to stderr. SIGINT/SIGTERM (or the end of --duration-ms) stop the
 * run cleanly: VCD closed, events flushed, summary written, exit 0.
 *
 * Time: by default the simulation is paced to the wall clock (it sleeps whenever simulated time
 * is ahead), which keeps the host's serial timing meaningful; when the machine cannot keep up,
 * the summary says how far behind it fell (max_behind_ms, behind_fraction: share of the pacing
 * checks more than 1 ms behind) and sim_s / wall_s is the speed ratio. Every measurement is in simulated time: cycle stamps (16 MHz)
 * in the events log and the summary, simulated nanoseconds in the VCD.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <inttypes.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_extint.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_core.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"
#include "sim_hex.h"
#include "sim_interrupts.h"
#include "sim_io.h"
#include "sim_irq.h"
#include "sim_vcd_file.h"

/* ATmega2560 data-space addresses and vectors (datasheet register summary). */
#define ADDR_TCCR3A 0x90
#define ADDR_OCR3AL 0x98
#define ADDR_OCR3BL 0x9A
#define ADDR_OCR3CL 0x9C
#define ADDR_TCCR4A 0xA0
#define ADDR_OCR4AL 0xA8
#define ADDR_OCR4BL 0xAA
#define VECTOR_USART0_RX 25
/* Data direction registers of the ports that carry the coil outputs (pins.h). */
#define ADDR_DDRA 0x21
#define ADDR_DDRC 0x27
#define ADDR_DDRE 0x2D
#define ADDR_DDRH 0x101

typedef struct pin_t {
  char port;
  int bit;
  const char *name;
} pin_t;

/* The board's pin map (firmware/board/pins.h): PWM outputs, then IN1/IN2 per channel. */
static const pin_t kTracedPins[] = {
    {'E', 3, "pwm0"}, {'E', 4, "pwm1"}, {'E', 5, "pwm2"}, {'H', 3, "pwm3"}, {'H', 4, "pwm4"},
    {'A', 0, "in1_0"}, {'A', 1, "in2_0"}, {'A', 2, "in1_1"}, {'A', 3, "in2_1"},
    {'A', 4, "in1_2"}, {'A', 5, "in2_2"}, {'A', 6, "in1_3"}, {'A', 7, "in2_3"},
    {'C', 7, "in1_4"}, {'C', 6, "in2_4"},
};
#define N_TRACED (sizeof(kTracedPins) / sizeof(kTracedPins[0]))

static const uint16_t kOcrAddr[5] = {ADDR_OCR3AL, ADDR_OCR3BL, ADDR_OCR3CL, ADDR_OCR4AL, ADDR_OCR4BL};

static volatile sig_atomic_t g_stop;
static avr_t *g_avr;
static FILE *g_events;

/* Bytes the pty pushed into the UART, waiting for their receive-complete time. */
static uint8_t g_rx_pending[1024];
static unsigned g_rx_head, g_rx_tail;

/* Main-loop passes: D13 (PB7) toggles once per pass. */
static uint64_t g_loop_last, g_loop_count, g_loop_max, g_loop_max_at, g_loop_sum;
static uint64_t g_rx_bytes, g_tx_bytes;

static void (*g_mcu_reset)(struct avr_t *avr);

/* CPU accounting: asleep vs awake, and per interrupt vector (ATmega2560: 57 vectors of 4 bytes). */
#define N_VECTORS 57
#define VECTOR_BYTES 4
#define OPCODE_RETI 0x9518
static uint64_t g_sleep_cycles, g_isr_cycles[N_VECTORS], g_isr_count[N_VECTORS];
static int g_isr_vec = -1; /* the vector being serviced, -1 in the main line */
static uint64_t g_isr_start;
static int g_log_isrs;
static int g_exact; /* one instruction per step: the accounting below is valid */

/* --duty-log: the decoded duties as last written, the file, and the wall-clock epoch. */
static FILE *g_duty_log;
static int g_duty_last[5] = {0, 0, 0, 0, 0};
static int g_duty_realtime;
static double g_epoch_s;
static double wall_s(void);
static void duty_check(void);

/* Pacing: how far behind the wall clock the simulation fell. Past BEHIND_LIMIT_S (half the
 * firmware's 100 ms watchdog) the firmware no longer sees the host's timing: the bytes that
 * queued in the pty reach it in a burst, then nothing while it catches up, so its watchdog (in
 * simulated time) can trip on a host that was on time. Each such episode is counted, the first
 * and the last one's start kept (the summary's first_behind_s, last_behind_s: s since the epoch,
 * -1 when none), with the end of the last one that ended (caught_up_s, back within half the
 * limit) and whether one lasted to the end (behind_at_end); the first ten are logged. */
#define BEHIND_LIMIT_S 0.05
static double g_max_behind_s, g_max_behind_at_s, g_first_behind_s = -1.0, g_last_behind_s = -1.0;
static double g_caught_up_s = -1.0; /* when the last episode ended (-1: none ended) */
static uint64_t g_pace_checks, g_pace_behind, g_behind_episodes;
static int g_in_behind_episode;

/* --inject: the byte stream, where it is, and the frame currently allowed into the UART. */
static uint8_t *g_inject;
static size_t g_inject_len, g_inject_pos, g_inject_end;
static uint64_t g_inject_period, g_inject_next;
static int g_uart_full;
#define INJECT_POLL_CYCLES 40

/* --profile: cycles per flash word (256 KiB of flash), counted at every instruction. The
 * current main-loop pass's instructions wait in g_pass_pc/g_pass_dt and count only if the
 * pass lasts at least g_profile_min_pass cycles (--profile-min-pass: where do the long
 * passes go?). */
#define FLASH_WORDS (128 * 1024)
#define PASS_STEPS 262144
static uint64_t *g_profile;
static uint64_t g_profile_min_pass;
static uint32_t g_pass_pc[PASS_STEPS];
static uint16_t g_pass_dt[PASS_STEPS];
static unsigned g_pass_n;

static void profile_step(uint32_t pc_word, uint64_t cycles) {
  if (g_pass_n < PASS_STEPS) {
    g_pass_pc[g_pass_n] = pc_word;
    g_pass_dt[g_pass_n++] = (uint16_t)(cycles > 0xFFFF ? 0xFFFF : cycles);
  }
}

static void profile_end_pass(uint64_t pass_cycles) {
  if (g_profile && pass_cycles >= g_profile_min_pass) {
    for (unsigned i = 0; i < g_pass_n; ++i)
      if (g_pass_pc[i] < FLASH_WORDS) g_profile[g_pass_pc[i]] += g_pass_dt[i];
  }
  g_pass_n = 0;
}

static avr_cycle_count_t on_inject_tick(struct avr_t *avr, avr_cycle_count_t when, void *param);

/* --hang-spin: the flash word the spin replaced, put back at the next reset (a reset ends the
 * hang; flash keeps what was programmed). */
static long g_spin_at = -1;
static uint8_t g_spin_saved[2];

static void on_reset(struct avr_t *avr) {
  g_uart_full = 0;  /* the reset empties the UART's FIFO (no XON follows) */
  if (g_spin_at >= 0) {
    avr->flash[g_spin_at] = g_spin_saved[0];
    avr->flash[g_spin_at + 1] = g_spin_saved[1];
    g_spin_at = -1;
  }
  if (g_events) fprintf(g_events, "%" PRIu64 " reset %u\n", avr->cycle, avr->data[0x54] /* MCUSR */);
  g_loop_last = 0;  /* a pass never spans a reset */
  g_isr_vec = -1;   /* nor does an interrupt */
  if (g_mcu_reset) g_mcu_reset(avr);
  /* A reset clears every cycle timer: the injected stream goes on. */
  if (g_inject && g_inject_pos < g_inject_len) avr_cycle_timer_register(avr, INJECT_POLL_CYCLES, on_inject_tick, NULL);
}

static void on_signal(int sig) {
  (void)sig;
  g_stop = 1;
}

static void on_uart_input(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (g_rx_head - g_rx_tail < sizeof(g_rx_pending)) {
    g_rx_pending[g_rx_head++ % sizeof(g_rx_pending)] = (uint8_t)value;
  }
}

static void on_rx_pending(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (!value) return;
  int byte = -1;
  if (g_rx_tail != g_rx_head) byte = g_rx_pending[g_rx_tail++ % sizeof(g_rx_pending)];
  ++g_rx_bytes;
  if (g_events) fprintf(g_events, "%" PRIu64 " rx %d\n", g_avr->cycle, byte);
}

static void on_uart_output(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  ++g_tx_bytes;
  if (g_events) fprintf(g_events, "%" PRIu64 " tx %u\n", g_avr->cycle, value & 0xFF);
}

static void on_ocr_write(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  const int ch = (int)(intptr_t)param;
  /* avr-gcc writes the high byte first; this fires on the low byte, completing the write. */
  const unsigned ocr = (value & 0xFF) | ((unsigned)g_avr->data[kOcrAddr[ch] + 1] << 8);
  if (g_events) fprintf(g_events, "%" PRIu64 " ocr %d %u\n", g_avr->cycle, ch, ocr);
  duty_check();
}

static void on_tccra_write(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  /* simavr raises this IRQ on reads of the register too: log changes only. */
  static int last[8] = {-1, -1, -1, -1, -1, -1, -1, -1};
  const int timer = (int)(intptr_t)param;
  duty_check();
  if ((int)(value & 0xFF) == last[timer]) return;
  last[timer] = (int)(value & 0xFF);
  if (g_events) fprintf(g_events, "%" PRIu64 " tccra %d %u\n", g_avr->cycle, timer, value & 0xFF);
}

static void on_ddr_write(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  /* Like TCCRnA, reads raise this too: log changes only. */
  static int last[4] = {-1, -1, -1, -1};
  static const char kPort[4] = {'A', 'C', 'E', 'H'};
  const int i = (int)(intptr_t)param;
  if ((int)(value & 0xFF) == last[i]) return;
  last[i] = (int)(value & 0xFF);
  if (g_events) fprintf(g_events, "%" PRIu64 " ddr %d %u\n", g_avr->cycle, kPort[i], value & 0xFF);
}

/* The channel wiring of firmware/board/pins.h as data-space addresses and bits. */
#define ADDR_PORTA 0x22
#define ADDR_PORTC 0x28
#define ADDR_PORTE 0x2E
#define ADDR_PORTH 0x102
typedef struct channel_regs_t {
  uint16_t tccra, pwm_port, in1_port, in2_port;
  uint8_t com_bit, pwm_bit, in1_bit, in2_bit;
} channel_regs_t;
static const channel_regs_t kChannelRegs[5] = {
    {ADDR_TCCR3A, ADDR_PORTE, ADDR_PORTA, ADDR_PORTA, 7 /* COM3A1 */, 3, 0, 1},
    {ADDR_TCCR3A, ADDR_PORTE, ADDR_PORTA, ADDR_PORTA, 5 /* COM3B1 */, 4, 2, 3},
    {ADDR_TCCR3A, ADDR_PORTE, ADDR_PORTA, ADDR_PORTA, 3 /* COM3C1 */, 5, 4, 5},
    {ADDR_TCCR4A, ADDR_PORTH, ADDR_PORTA, ADDR_PORTA, 7 /* COM4A1 */, 3, 6, 7},
    {ADDR_TCCR4A, ADDR_PORTH, ADDR_PORTC, ADDR_PORTC, 5 /* COM4B1 */, 4, 7, 6},
};
#define PWM_TOP_COUNTS 2000

/* One channel's drive as the bridge sees it: signed counts of PWM_TOP_COUNTS. */
static int channel_duty(const avr_t *avr, int ch) {
  const channel_regs_t *c = &kChannelRegs[ch];
  const int in1 = (avr->data[c->in1_port] >> c->in1_bit) & 1, in2 = (avr->data[c->in2_port] >> c->in2_bit) & 1;
  if (in1 == in2) return 0; /* both low: off (both high would be a brake; the firmware never does it) */
  int counts;
  if ((avr->data[c->tccra] >> c->com_bit) & 1) {
    counts = (avr->data[kOcrAddr[ch]] | (avr->data[kOcrAddr[ch] + 1] << 8)) + 1;
    if (counts > PWM_TOP_COUNTS) counts = PWM_TOP_COUNTS;
  } else {
    counts = ((avr->data[c->pwm_port] >> c->pwm_bit) & 1) ? PWM_TOP_COUNTS : 0;
  }
  return in2 ? -counts : counts;
}

/* A register of the coil outputs was written: log the duties if they changed. */
static void duty_check(void) {
  if (!g_duty_log) return;
  int d[5], changed = 0;
  for (int ch = 0; ch < 5; ++ch) {
    d[ch] = channel_duty(g_avr, ch);
    changed |= d[ch] != g_duty_last[ch];
  }
  if (!changed) return;
  memcpy(g_duty_last, d, sizeof d);
  const double t = g_duty_realtime ? wall_s() - g_epoch_s : (double)g_avr->cycle / g_avr->frequency;
  fprintf(g_duty_log, "%.6f,%d,%d,%d,%d,%d,0\n", t, d[0], d[1], d[2], d[3], d[4]);
  fflush(g_duty_log); /* the HIL world follows the file as it grows */
}

static void on_coil_reg(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  (void)param;
  duty_check();
}

/* --log-isrs also logs 'cycle txq' when the main line sets UDRIE0 (a frame queued for
 * transmission: the firmware's start_transmit). simavr raises this on the read of the
 * read-modify-write too, 2 cycles earlier. */
#define ADDR_UCSR0B 0xC1
static void on_ucsr0b(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (g_isr_vec < 0 && (value & 0x20) && g_events && g_log_isrs) fprintf(g_events, "%" PRIu64 " txq\n", g_avr->cycle);
}

static uint64_t g_log_passes_from = UINT64_MAX;
static uint64_t g_trace_from = UINT64_MAX, g_trace_to; /* --trace FROM TO: 'cycle pc' per instruction */ /* --log-passes N: 'pass' events of >= N cycles */

static void on_loop_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  (void)param;
  const uint64_t now = g_avr->cycle;
  profile_end_pass(g_loop_last != 0 ? now - g_loop_last : 0);
  if (g_loop_last != 0) {
    const uint64_t pass = now - g_loop_last;
    if (g_events && pass >= g_log_passes_from) fprintf(g_events, "%" PRIu64 " pass %" PRIu64 "\n", g_loop_last, pass);
    ++g_loop_count;
    g_loop_sum += pass;
    if (pass > g_loop_max) {
      g_loop_max = pass;
      g_loop_max_at = now;
    }
  }
  g_loop_last = now;
}

static void on_uart_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  (void)param;
  g_uart_full = 0;
}

static void on_uart_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  (void)param;
  g_uart_full = 1;
}

/* Push the allowed bytes into the UART while its FIFO has room; open the next frame on time. */
static avr_cycle_count_t on_inject_tick(struct avr_t *avr, avr_cycle_count_t when, void *param) {
  (void)param;
  if (g_inject_pos >= g_inject_end && g_inject_pos < g_inject_len && when >= g_inject_next) {
    if (g_inject_period == 0) {
      g_inject_end = g_inject_len;
    } else {
      const uint8_t *z = memchr(g_inject + g_inject_pos, 0, g_inject_len - g_inject_pos);
      g_inject_end = z ? (size_t)(z - g_inject) + 1 : g_inject_len;
      g_inject_next += g_inject_period;
    }
  }
  avr_irq_t *in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  while (g_inject_pos < g_inject_end && !g_uart_full) avr_raise_irq(in, g_inject[g_inject_pos++]);
  return g_inject_pos < g_inject_len ? when + INJECT_POLL_CYCLES : 0;
}

static int start_inject(const char *path, double period_us, double at_ms) {
  FILE *f = fopen(path, "rb");
  if (!f) {
    fprintf(stderr, "harness: cannot read %s: %s\n", path, strerror(errno));
    return 2;
  }
  fseek(f, 0, SEEK_END);
  const long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  g_inject = malloc(n > 0 ? (size_t)n : 1);
  g_inject_len = n > 0 ? fread(g_inject, 1, (size_t)n, f) : 0;
  fclose(f);
  g_inject_period = (uint64_t)(period_us * 1e-6 * g_avr->frequency);
  g_inject_next = (uint64_t)(at_ms * 1e-3 * g_avr->frequency);
  avr_cycle_timer_register(g_avr, g_inject_next > 0 ? g_inject_next : 1, on_inject_tick, NULL);
  return 0;
}

static double wall_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void usage(const char *argv0) {
  fprintf(stderr,
          "usage: %s [--vcd PATH] [--events PATH] [--summary PATH] [--duration-ms N]\n"
          "          [--no-realtime] [--mcu NAME] [--freq HZ] [--hang-at-ms T --hang-pc ADDR [--hang-spin]]\n"
          "          [--bootloader HEX] [--profile PATH [--profile-min-pass CYCLES]] [--log-passes CYCLES]\n"
          "          [--inject PATH [--inject-period-us P] [--inject-at-ms T]]\n"
          "          [--stack-from ADDR] [--log-isrs] [--duty-log PATH] ELF\n",
          argv0);
}

#define STACK_PAINT 0xAA

/* Deepest stack: from the bottom of the painted region up, the first byte the stack touched. */
static long stack_max_bytes(long stack_from) {
  if (stack_from < 0) return -1;
  long a = stack_from;
  while (a <= (long)g_avr->ramend && g_avr->data[a] == STACK_PAINT) ++a;
  return (long)g_avr->ramend + 1 - a;
}

static void write_summary(const char *path, double sim_s, double wall_elapsed_s, long stack_bytes) {
  char sleep_s[24] = "null", awake_s[24] = "null";
  if (g_exact) {
    snprintf(sleep_s, sizeof sleep_s, "%" PRIu64, g_sleep_cycles);
    snprintf(awake_s, sizeof awake_s, "%" PRIu64, g_avr->cycle - g_sleep_cycles);
  }
  FILE *f = fopen(path, "w");
  if (!f) {
    fprintf(stderr, "harness: cannot write %s: %s\n", path, strerror(errno));
    return;
  }
  fprintf(f,
          "{\"frequency_hz\": %" PRIu32 ", \"cycles\": %" PRIu64 ", \"sim_s\": %.6f, \"wall_s\": %.6f,\n"
          " \"loop_passes\": %" PRIu64 ", \"loop_max_cycles\": %" PRIu64 ", \"loop_max_at_cycle\": %" PRIu64
          ", \"loop_mean_cycles\": %.1f,\n"
          " \"rx_bytes\": %" PRIu64 ", \"tx_bytes\": %" PRIu64 ", \"stack_max_bytes\": %ld, \"state\": %d,\n"
          " \"sleep_cycles\": %s, \"awake_cycles\": %s"
          ", \"max_behind_ms\": %.3f, \"behind_fraction\": %.6f,\n \"max_behind_at_s\": %.6f, \"behind_limit_ms\": %.1f"
          ", \"behind_episodes\": %" PRIu64 ", \"first_behind_s\": %.6f, \"last_behind_s\": %.6f,\n \"caught_up_s\": %.6f, \"behind_at_end\": %d"
          ", \"isr_cycles\": %s",
          g_avr->frequency, g_avr->cycle, sim_s, wall_elapsed_s, g_loop_count, g_loop_max, g_loop_max_at,
          g_loop_count ? (double)g_loop_sum / (double)g_loop_count : 0.0, g_rx_bytes, g_tx_bytes,
          stack_bytes, g_avr->state, sleep_s, awake_s, g_max_behind_s * 1e3,
          g_pace_checks ? (double)g_pace_behind / (double)g_pace_checks : 0.0, g_max_behind_at_s, BEHIND_LIMIT_S * 1e3,
          g_behind_episodes, g_first_behind_s, g_last_behind_s, g_caught_up_s, g_in_behind_episode,
          g_exact ? "{" : "null");
  if (g_exact) {
    const char *sep = "";
    for (int v = 0; v < N_VECTORS; ++v) {
      if (!g_isr_count[v]) continue;
      fprintf(f, "%s\"%d\": [%" PRIu64 ", %" PRIu64 "]", sep, v, g_isr_count[v], g_isr_cycles[v]);
      sep = ", ";
    }
    fprintf(f, "}");
  }
  fprintf(f, "}\n");
  fclose(f);
}

static void write_profile(const char *path) {
  FILE *f = fopen(path, "w");
  if (!f) {
    fprintf(stderr, "harness: cannot write %s: %s\n", path, strerror(errno));
    return;
  }
  fprintf(f, "# pc cycles  (every instruction counted)\n");
  for (uint32_t w = 0; w < FLASH_WORDS; ++w)
    if (g_profile[w]) fprintf(f, "0x%05x %" PRIu64 "\n", w * 2, g_profile[w]);
  fclose(f);
}

/* Everything the command line sets. */
typedef struct options_t {
  const char *vcd_path, *events_path, *summary_path, *elf_path, *profile_path, *bootloader_path, *inject_path;
  const char *duty_log_path;
  double inject_period_us, inject_at_ms;
  const char *mcu;
  uint32_t freq;
  double duration_ms, hang_at_ms;
  long hang_pc, stack_from;
  int realtime, hang_spin;
} options_t;

/* Parse argv into *o; returns -1 to go on, else the exit code (0 for --help). */
static int parse_options(int argc, char **argv, options_t *o) {
  memset(o, 0, sizeof *o);
  o->mcu = "atmega2560";
  o->freq = 16000000;
  o->realtime = 1;
  o->hang_at_ms = -1;
  o->hang_pc = -1;
  o->stack_from = -1;
  o->inject_at_ms = 10;
  for (int i = 1; i < argc; ++i) {
    const char *a = argv[i];
    const int has_value = i + 1 < argc;
    if (!strcmp(a, "--vcd") && has_value) o->vcd_path = argv[++i];
    else if (!strcmp(a, "--events") && has_value) o->events_path = argv[++i];
    else if (!strcmp(a, "--summary") && has_value) o->summary_path = argv[++i];
    else if (!strcmp(a, "--duration-ms") && has_value) o->duration_ms = atof(argv[++i]);
    else if (!strcmp(a, "--mcu") && has_value) o->mcu = argv[++i];
    else if (!strcmp(a, "--freq") && has_value) o->freq = (uint32_t)strtoul(argv[++i], NULL, 0);
    else if (!strcmp(a, "--hang-at-ms") && has_value) o->hang_at_ms = atof(argv[++i]);
    else if (!strcmp(a, "--hang-pc") && has_value) o->hang_pc = strtol(argv[++i], NULL, 0);
    else if (!strcmp(a, "--hang-spin")) o->hang_spin = 1;
    else if (!strcmp(a, "--bootloader") && has_value) o->bootloader_path = argv[++i];
    else if (!strcmp(a, "--inject") && has_value) o->inject_path = argv[++i];
    else if (!strcmp(a, "--inject-period-us") && has_value) o->inject_period_us = atof(argv[++i]);
    else if (!strcmp(a, "--inject-at-ms") && has_value) o->inject_at_ms = atof(argv[++i]);
    else if (!strcmp(a, "--profile") && has_value) o->profile_path = argv[++i];
    else if (!strcmp(a, "--profile-min-pass") && has_value) g_profile_min_pass = strtoull(argv[++i], NULL, 0);
    else if (!strcmp(a, "--log-passes") && has_value) g_log_passes_from = strtoull(argv[++i], NULL, 0);
    else if (!strcmp(a, "--stack-from") && has_value) o->stack_from = strtol(argv[++i], NULL, 0);
    else if (!strcmp(a, "--log-isrs")) g_log_isrs = 1;
    else if (!strcmp(a, "--trace") && i + 2 < argc) {
      g_trace_from = strtoull(argv[++i], NULL, 0);
      g_trace_to = strtoull(argv[++i], NULL, 0);
    }
    else if (!strcmp(a, "--duty-log") && has_value) o->duty_log_path = argv[++i];
    else if (!strcmp(a, "--no-realtime")) o->realtime = 0;
    else if (!strcmp(a, "--realtime")) o->realtime = 1;
    else if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
      usage(argv[0]);
      return 0;
    } else if (a[0] != '-' && !o->elf_path) o->elf_path = a;
    else {
      fprintf(stderr, "harness: unknown or incomplete option %s\n", a);
      usage(argv[0]);
      return 2;
    }
  }
  if (!o->elf_path) {
    usage(argv[0]);
    return 2;
  }
  if ((o->hang_at_ms >= 0) != (o->hang_pc >= 0)) {
    fprintf(stderr, "harness: --hang-at-ms and --hang-pc go together\n");
    return 2;
  }
  if (access(o->elf_path, R_OK) != 0) {
    fprintf(stderr, "harness: cannot read the firmware image %s: %s (build it: make -C firmware avr)\n",
            o->elf_path, strerror(errno));
    return 2;
  }
  return -1;
}

/* Copy an Intel-hex bootloader into flash and make its first address the reset vector. */
static int load_bootloader(const char *path) {
  ihex_chunk_p chunks = NULL;
  const int n = read_ihex_chunks(path, &chunks);
  if (n <= 0) {
    fprintf(stderr, "harness: cannot read the bootloader %s as Intel hex\n", path);
    return 2;
  }
  uint32_t start = UINT32_MAX;
  for (int i = 0; i < n; ++i) {
    if (chunks[i].baseaddr + chunks[i].size > g_avr->flashend + 1) {
      fprintf(stderr, "harness: the bootloader %s does not fit the flash\n", path);
      free_ihex_chunks(chunks);
      return 2;
    }
    memcpy(g_avr->flash + chunks[i].baseaddr, chunks[i].data, chunks[i].size);
    if (chunks[i].baseaddr < start) start = chunks[i].baseaddr;
  }
  free_ihex_chunks(chunks);
  g_avr->reset_pc = start;
  g_avr->pc = start;
  fprintf(stderr, "harness: bootloader %s at 0x%05x\n", path, start);
  return 0;
}

static void on_avr_sleep(avr_t *avr, avr_cycle_count_t how_long) {
  (void)avr;
  (void)how_long;
}

/* Read the ELF, make the MCU, load the image (and a bootloader), paint the stack. */
static int load_firmware(const options_t *o) {
  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (elf_read_firmware(o->elf_path, &fw) != 0) {
    fprintf(stderr, "harness: %s is not a readable AVR ELF image\n", o->elf_path);
    return 2;
  }
  strncpy(fw.mmcu, o->mcu, sizeof(fw.mmcu) - 1);
  fw.frequency = o->freq;
  g_avr = avr_make_mcu_by_name(fw.mmcu);
  if (!g_avr) {
    fprintf(stderr, "harness: simavr does not know the MCU %s\n", fw.mmcu);
    return 2;
  }
  avr_init(g_avr);
  avr_load_firmware(g_avr, &fw);
  g_avr->frequency = o->freq;
  if (o->bootloader_path && load_bootloader(o->bootloader_path) != 0) return 2;
  if (o->stack_from >= 0) {
    if (o->stack_from > (long)g_avr->ramend) {
      fprintf(stderr, "harness: --stack-from 0x%lx is beyond RAMEND 0x%x\n", o->stack_from, g_avr->ramend);
      return 2;
    }
    memset(g_avr->data + o->stack_from, STACK_PAINT, g_avr->ramend + 1 - o->stack_from);
  }
  g_mcu_reset = g_avr->reset;
  g_avr->reset = on_reset;
  /* simavr's own sleep callback paces the AVR's sleep to the wall clock (a usleep and a
   * clock_gettime per sleep step), even with --no-realtime: replaced by one that only lets
   * simavr skip to its next timer event. Pacing is pace()'s job. */
  g_avr->sleep = on_avr_sleep;
  /* simavr polls a level-triggered external interrupt pin every cycle while it is low, even
   * with the interrupt disabled; INT4/INT5 share PE4/PE5 with two coil PWM outputs, low
   * whenever a coil is off, which pinned a sleeping AVR to 2-cycle steps. The firmware uses no
   * external interrupt, so the strict level emulation is off. */
  for (uint8_t i = 0; i < 8; ++i) avr_extint_set_strict_lvl_trig(g_avr, i, 0);
  return 0;
}

/* The UART, PWM, DDR and loop-pin observers that feed the events log and the statistics. */
static void watch_io(void) {
  avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT), on_uart_input, NULL);
  avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_output, NULL);
  avr_irq_register_notify(avr_get_interrupt_irq(g_avr, VECTOR_USART0_RX) + AVR_INT_IRQ_PENDING, on_rx_pending, NULL);
  for (int ch = 0; ch < 5; ++ch) {
    avr_irq_register_notify(avr_iomem_getirq(g_avr, kOcrAddr[ch], NULL, AVR_IOMEM_IRQ_ALL), on_ocr_write,
                            (void *)(intptr_t)ch);
  }
  avr_irq_register_notify(avr_iomem_getirq(g_avr, ADDR_TCCR3A, NULL, AVR_IOMEM_IRQ_ALL), on_tccra_write, (void *)3);
  avr_irq_register_notify(avr_iomem_getirq(g_avr, ADDR_TCCR4A, NULL, AVR_IOMEM_IRQ_ALL), on_tccra_write, (void *)4);
  avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 7), on_loop_pin, NULL);
  if (g_log_isrs)
    avr_irq_register_notify(avr_iomem_getirq(g_avr, ADDR_UCSR0B, NULL, AVR_IOMEM_IRQ_ALL), on_ucsr0b, NULL);
  if (g_duty_log) {
    static const uint16_t kPortAddr[4] = {ADDR_PORTA, ADDR_PORTC, ADDR_PORTE, ADDR_PORTH};
    for (int i = 0; i < 4; ++i)
      avr_irq_register_notify(avr_iomem_getirq(g_avr, kPortAddr[i], NULL, AVR_IOMEM_IRQ_ALL), on_coil_reg, NULL);
  }
  static const uint16_t kDdrAddr[4] = {ADDR_DDRA, ADDR_DDRC, ADDR_DDRE, ADDR_DDRH};
  for (int i = 0; i < 4; ++i) {
    avr_irq_register_notify(avr_iomem_getirq(g_avr, kDdrAddr[i], NULL, AVR_IOMEM_IRQ_ALL), on_ddr_write,
                            (void *)(intptr_t)i);
  }
}

static int start_vcd(const char *path, avr_vcd_t *vcd) {
  if (avr_vcd_init(g_avr, path, vcd, 1000 /* flush period, us */) != 0) {
    fprintf(stderr, "harness: cannot write %s\n", path);
    return 2;
  }
  for (size_t i = 0; i < N_TRACED; ++i) {
    avr_vcd_add_signal(vcd, avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ(kTracedPins[i].port), kTracedPins[i].bit), 1,
                       kTracedPins[i].name);
  }
  avr_vcd_start(vcd);
  return 0;
}

/* The injected hang (--hang-at-ms): jump to the hang address, optionally made a spin first. */
static void inject_hang(const options_t *o) {
  if (g_events) fprintf(g_events, "%" PRIu64 " hang %ld\n", g_avr->cycle, o->hang_pc);
  if (o->hang_spin) {  /* rjmp .-2 (0xCFFF): a jump to itself, the interrupts untouched */
    g_spin_at = o->hang_pc;
    g_spin_saved[0] = g_avr->flash[o->hang_pc];
    g_spin_saved[1] = g_avr->flash[o->hang_pc + 1];
    g_avr->flash[o->hang_pc] = 0xFF;
    g_avr->flash[o->hang_pc + 1] = 0xCF;
    /* The jump may land inside a cli section: a hung main loop, not a hung CPU, has its
     * interrupts on. */
    avr_sreg_set(g_avr, S_I, 1);
  }
  g_avr->pc = (avr_flashaddr_t)o->hang_pc;
}

/* The pseudo-terminal bridge, in the simulation's own thread (simavr's uart_pty moves bytes
 * in a thread of its own that wakes about once a millisecond each way, which added ~2 ms to
 * every round trip): bytes the host writes enter UART0's receive FIFO while simavr has room
 * for them (its XON/XOFF; the UART then delivers them at its baud rate), bytes the AVR sends
 * are written to the pty at the next pump, at most PUMP_US of simulated time later. */
#define PUMP_US 50
static int g_pty_fd = -1, g_pty_slave = -1;
static char g_pty_name[128];
static uint8_t g_host_in[4096];
static unsigned g_host_in_head, g_host_in_tail;
static uint8_t g_host_out[16384];
static unsigned g_host_out_head, g_host_out_tail;

static int pty_open(void) {
  g_pty_fd = posix_openpt(O_RDWR | O_NOCTTY);
  if (g_pty_fd < 0 || grantpt(g_pty_fd) != 0 || unlockpt(g_pty_fd) != 0) return -1;
  const char *name = ptsname(g_pty_fd);
  if (!name) return -1;
  snprintf(g_pty_name, sizeof g_pty_name, "%s", name);
  /* The slave stays open here too: the master never sees a hang-up while the host
   * reconnects. Raw, like a USB serial port. */
  g_pty_slave = open(name, O_RDWR | O_NOCTTY);
  if (g_pty_slave < 0) return -1;
  struct termios t;
  if (tcgetattr(g_pty_slave, &t) == 0) {
    cfmakeraw(&t);
    tcsetattr(g_pty_slave, TCSANOW, &t);
  }
  fcntl(g_pty_fd, F_SETFL, fcntl(g_pty_fd, F_GETFL) | O_NONBLOCK);
  return 0;
}

static void on_uart_to_host(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (g_host_out_head - g_host_out_tail < sizeof g_host_out)
    g_host_out[g_host_out_head++ % sizeof g_host_out] = (uint8_t)value;
}

/* Move bytes both ways without blocking. */
static void pty_pump(void) {
  if (g_pty_fd < 0) return;
  while (g_host_out_tail != g_host_out_head) {
    const unsigned at = g_host_out_tail % sizeof g_host_out;
    unsigned n = g_host_out_head - g_host_out_tail;
    if (n > sizeof g_host_out - at) n = sizeof g_host_out - at;
    const ssize_t w = write(g_pty_fd, g_host_out + at, n);
    if (w <= 0) break; /* full (nobody reads) or closed: the bytes wait */
    g_host_out_tail += (unsigned)w;
  }
  if (g_host_in_head - g_host_in_tail < sizeof g_host_in / 2) {
    uint8_t buf[1024];
    const ssize_t r = read(g_pty_fd, buf, sizeof buf);
    for (ssize_t i = 0; i < r; ++i) g_host_in[g_host_in_head++ % sizeof g_host_in] = buf[i];
  }
  avr_irq_t *in = avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  while (g_host_in_tail != g_host_in_head && !g_uart_full) avr_raise_irq(in, g_host_in[g_host_in_tail++ % sizeof g_host_in]);
}

/* Sleep while simulated time is ahead of the wall clock (checked every PUMP_US simulated),
 * waking early when the host writes. */
static void pace(double t0) {
  const double wall_since_s = wall_s() - t0;
  const double ahead_s = (double)g_avr->cycle / g_avr->frequency - wall_since_s;
  ++g_pace_checks;
  if (-ahead_s > g_max_behind_s) {
    g_max_behind_s = -ahead_s;
    g_max_behind_at_s = wall_since_s;
  }
  if (ahead_s < -0.001) ++g_pace_behind;
  if (-ahead_s > BEHIND_LIMIT_S && !g_in_behind_episode) {
    g_in_behind_episode = 1;
    if (g_behind_episodes++ < 10)
      fprintf(stderr, "harness: simulation %.0f ms behind the wall clock at %.3f s (limit %.0f ms)\n", -ahead_s * 1e3,
              wall_since_s, BEHIND_LIMIT_S * 1e3);
    if (g_first_behind_s < 0) g_first_behind_s = wall_since_s;
    g_last_behind_s = wall_since_s;
  } else if (-ahead_s < BEHIND_LIMIT_S / 2 && g_in_behind_episode) {
    g_in_behind_episode = 0;
    g_caught_up_s = wall_since_s;
  }
  if (ahead_s > 0.0002) {
    struct timespec ts = {(time_t)ahead_s, (long)((ahead_s - (time_t)ahead_s) * 1e9)};
    struct pollfd pfd = {g_pty_fd, POLLIN, 0};
    if (g_pty_fd >= 0 && g_host_in_head - g_host_in_tail < sizeof g_host_in / 2) ppoll(&pfd, 1, &ts, NULL);
    else nanosleep(&ts, NULL);
  }
}

/* Interrupt accounting: an interrupt entry lands the PC on its vector; reti ends it. AVR
 * interrupts do not nest (the firmware has no ISR_NOBLOCK). */
static void isr_begin(int vec) {
  g_isr_vec = vec;
  g_isr_start = g_avr->cycle;
}

static void isr_end(void) {
  const uint64_t n = g_avr->cycle - g_isr_start;
  g_isr_cycles[g_isr_vec] += n;
  ++g_isr_count[g_isr_vec];
  if (g_log_isrs && g_events) fprintf(g_events, "%" PRIu64 " isr %d %" PRIu64 "\n", g_isr_start, g_isr_vec, n);
  g_isr_vec = -1;
}

/* Run until a signal, the end of --duration-ms, or a crash; returns the last CPU state. */
static int run(const options_t *o, double t0) {
  const uint64_t freq = o->freq;
  const uint64_t end_cycle = o->duration_ms > 0 ? (uint64_t)(o->duration_ms * 1e-3 * freq) : UINT64_MAX;
  const uint64_t pace_every = freq / (1000000 / PUMP_US);
  const uint64_t hang_cycle = o->hang_at_ms >= 0 ? (uint64_t)(o->hang_at_ms * 1e-3 * freq) : UINT64_MAX;
  uint64_t next_pace = pace_every;
  const avr_cycle_count_t sleep_limit = freq / 1000;
  int hung = 0;
  int state = cpu_Running;
  /* Exact mode (--profile, --log-isrs, --trace): one instruction per avr_run(), so every
   * instruction, interrupt and sleep is accounted for. Otherwise (the HIL path) simavr runs
   * up to PUMP_US of instructions per call, several times faster; the summary then has no
   * interrupt or sleep figures (null). */
  g_exact = g_profile || g_log_isrs || g_trace_from != UINT64_MAX;
  if (!g_exact) g_avr->run_cycle_limit = pace_every;
  while (!g_stop && g_avr->cycle < end_cycle) {
    if (!hung && g_avr->cycle >= hang_cycle) {
      inject_hang(o);
      hung = 1;
    }
    if (!g_exact) {
      state = avr_run(g_avr);
    } else {
      const uint32_t pc = g_avr->pc;
      const uint64_t before = g_avr->cycle;
      const int was_sleeping = g_avr->state == cpu_Sleeping;
      /* simavr's run_cycle_limit bounds both a sleep's skip to the next timer event and the
       * instructions one avr_run() may execute: one instruction per step while awake, up to
       * 1 ms of skipped sleep while asleep. */
      g_avr->run_cycle_limit = was_sleeping ? sleep_limit : 1;
      if (!was_sleeping) g_avr->run_cycle_count = 1;
      const int reti = g_isr_vec >= 0 && (g_avr->flash[pc] | (g_avr->flash[pc + 1] << 8)) == OPCODE_RETI;
      state = avr_run(g_avr); /* one instruction (or one interrupt entry) */
      const uint64_t dt = g_avr->cycle - before;
      if (g_profile && !was_sleeping) profile_step(pc / 2, dt); /* asleep is not time spent anywhere */
      if (before >= g_trace_from && before < g_trace_to && g_events)
        fprintf(g_events, "%" PRIu64 " pc %u %" PRIu64 "\n", before, pc, dt);
      /* A SLEEP and the skip to the next timer event come in one step: 1 cycle awake. */
      if (was_sleeping) g_sleep_cycles += dt;
      else if (g_avr->state == cpu_Sleeping && dt > 1) g_sleep_cycles += dt - 1;
      if (reti) isr_end();
      /* (simavr may service the next interrupt in the step of the previous one's reti) */
      if (g_isr_vec < 0 && g_avr->pc < N_VECTORS * VECTOR_BYTES && g_avr->pc != 0 && g_avr->pc % VECTOR_BYTES == 0)
        isr_begin(g_avr->pc / VECTOR_BYTES);
    }
    if (state == cpu_Done || state == cpu_Crashed) break;
    if (g_avr->cycle >= next_pace) {
      next_pace = g_avr->cycle + pace_every;
      if (o->realtime) pace(t0);
      pty_pump();
    }
  }
  return state;
}

int main(int argc, char **argv) {
  options_t o;
  const int parsed = parse_options(argc, argv, &o);
  if (parsed >= 0) return parsed;

  /* simavr prints banners on stdout (firmware loading, uart_pty): stdout is for our one
   * line, so everything else goes to stderr from here on. */
  fflush(stdout);
  const int path_fd = dup(STDOUT_FILENO);
  dup2(STDERR_FILENO, STDOUT_FILENO);

  if (load_firmware(&o) != 0) return 2;
  if (pty_open() != 0) {
    fprintf(stderr, "harness: could not create a pseudo-terminal: %s\n", strerror(errno));
    return 1;
  }
  avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_to_host, NULL);
  avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_uart_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_uart_xoff, NULL);
  fflush(stdout);
  if (o.events_path) {
    g_events = fopen(o.events_path, "w");
    if (!g_events) {
      fprintf(stderr, "harness: cannot write %s: %s\n", o.events_path, strerror(errno));
      return 2;
    }
    fprintf(g_events, "# cycle event args  (frequency_hz %" PRIu32 ")\n", o.freq);
  }
  if (o.duty_log_path) {
    g_duty_log = fopen(o.duty_log_path, "w");
    if (!g_duty_log) {
      fprintf(stderr, "harness: cannot write %s: %s\n", o.duty_log_path, strerror(errno));
      return 2;
    }
    g_duty_realtime = o.realtime;
  }
  watch_io();
  static avr_vcd_t vcd;
  if (o.vcd_path && start_vcd(o.vcd_path, &vcd) != 0) return 2;
  if (o.profile_path) g_profile = calloc(FLASH_WORDS, sizeof(uint64_t));
  if (o.inject_path && start_inject(o.inject_path, o.inject_period_us, o.inject_at_ms) != 0) return 2;

  /* The path line comes last, once everything is wired: a reader may open it at once. */
  dprintf(path_fd, "%s\n", g_pty_name);
  close(path_fd);
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  signal(SIGPIPE, SIG_IGN);

  const double t0 = wall_s();
  g_epoch_s = t0;
  if (g_duty_log) {
    fprintf(g_duty_log, "# epoch_monotonic_ns %.0f\nt_s,d0,d1,d2,d3,d4,faults\n", t0 * 1e9);
    fprintf(g_duty_log, "0.000000,0,0,0,0,0,0\n");
    fflush(g_duty_log);
  }
  const int state = run(&o, t0);
  const double sim_s = (double)g_avr->cycle / o.freq;
  const double wall_elapsed = wall_s() - t0;
  if (o.vcd_path) avr_vcd_close(&vcd);
  if (g_events) fclose(g_events);
  if (g_duty_log) fclose(g_duty_log);
  if (o.summary_path) write_summary(o.summary_path, sim_s, wall_elapsed, stack_max_bytes(o.stack_from));
  if (o.profile_path) write_profile(o.profile_path);
  pty_pump(); /* the last bytes out */
  if (state == cpu_Crashed) {
    fprintf(stderr, "harness: the AVR crashed at pc 0x%06x after %.6f s simulated\n", g_avr->pc, sim_s);
    return 1;
  }
  fprintf(stderr, "harness: stopped after %.6f s simulated (%.3f s wall)\n", sim_s, wall_elapsed);
  return 0;
}
