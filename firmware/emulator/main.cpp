// The firmware emulator: the portable core behind a pseudo-terminal, with byte pacing, fault
// injection, stalls, a duty log and a UNIX-socket query of the applied duties.
//
//   pentabot-emulator [--baud N] [--drop-rate P] [--corrupt-rate P] [--seed S]
//                     [--stall-at-ms T --stall-ms M] [--duty-log PATH] [--control PATH]
//                     [--hw-watchdog-ms N] [--link PATH] [--report-spec MAJOR.MINOR:HEXHASH]
// First line of stdout: the pty device path to open like a board (e.g. /dev/pts/7).
// Control socket protocol (one line per request): "duties" -> "t_us d0 d1 d2 d3 d4 faults",
// "epoch" -> CLOCK_MONOTONIC ns at emulator time 0,
// "stall MS" -> "ok" (the next loop pass sleeps MS ms), "quit" -> "ok" and exit.
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <string>
#include <vector>

#include "../core/core.h"
#include "../core/hal.h"

using namespace pentabot;

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int sig) { g_stop = sig; }

uint64_t now_ns() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000000ULL + (uint64_t)ts.tv_nsec;
}

struct Options {
  long baud = 0;  // 0 = unpaced
  double drop_rate = 0, corrupt_rate = 0;
  uint64_t seed = 0;
  long stall_at_ms = -1, stall_ms = 0;
  long hw_watchdog_ms = 0;  // 0 = no hardware-watchdog emulation
  bool report_as = false;   // --report-spec: pretend to be built from another spec
  unsigned report_major = 0, report_minor = 0;
  uint32_t report_hash = 0;
  std::string duty_log, control, link;
};

[[noreturn]] void usage(const char* msg) {
  fprintf(stderr, "pentabot-emulator: %s\n", msg);
  fprintf(stderr,
          "usage: pentabot-emulator [--baud N] [--drop-rate P] [--corrupt-rate P] [--seed S]\n"
          "       [--stall-at-ms T --stall-ms M] [--duty-log PATH] [--control PATH] [--hw-watchdog-ms N] [--link PATH]\n"
          "       [--report-spec MAJOR.MINOR:HEXHASH]\n");
  exit(2);
}

double parse_num(const char* name, const char* s, double lo, double hi) {
  char* end = nullptr;
  const double v = strtod(s, &end);
  if (!s[0] || *end || v < lo || v > hi) {
    char buf[160];
    snprintf(buf, sizeof buf, "%s: %s is not a number in [%g, %g]", name, s, lo, hi);
    usage(buf);
  }
  return v;
}

Options parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto val = [&]() -> const char* {
      if (i + 1 >= argc) usage((a + " needs a value").c_str());
      return argv[++i];
    };
    if (a == "--baud") o.baud = (long)parse_num("--baud", val(), 0, 20000000);
    else if (a == "--drop-rate") o.drop_rate = parse_num("--drop-rate", val(), 0, 1);
    else if (a == "--corrupt-rate") o.corrupt_rate = parse_num("--corrupt-rate", val(), 0, 1);
    else if (a == "--seed") o.seed = (uint64_t)parse_num("--seed", val(), 0, 1e18);
    else if (a == "--stall-at-ms") o.stall_at_ms = (long)parse_num("--stall-at-ms", val(), 0, 1e9);
    else if (a == "--stall-ms") o.stall_ms = (long)parse_num("--stall-ms", val(), 0, 1e7);
    else if (a == "--hw-watchdog-ms") o.hw_watchdog_ms = (long)parse_num("--hw-watchdog-ms", val(), 0, 1e7);
    else if (a == "--report-spec") {
      const char* v = val();
      unsigned long long h = 0;
      if (sscanf(v, "%u.%u:%llx", &o.report_major, &o.report_minor, &h) != 3 || o.report_major > 255 ||
          o.report_minor > 255 || h > 0xFFFFFFFFULL)
        usage("--report-spec wants MAJOR.MINOR:HEXHASH, e.g. 2.0:deadbeef");
      o.report_hash = (uint32_t)h;
      o.report_as = true;
    } else if (a == "--duty-log") o.duty_log = val();
    else if (a == "--control") o.control = val();
    else if (a == "--link") o.link = val();
    else if (a == "-h" || a == "--help") usage("emulated Maglev-Pentabot board on a pseudo-terminal");
    else usage(("unknown option " + a).c_str());
  }
  return o;
}

// splitmix64: seeded, reproducible fault injection.
struct Rng {
  uint64_t s;
  uint64_t next() {
    uint64_t z = (s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }
  double uniform() { return (double)(next() >> 11) * (1.0 / 9007199254740992.0); }
};

// A fixed-size byte ring (the UART buffers of the emulated board).
template <size_t N>
struct Ring {
  uint8_t buf[N];
  size_t head = 0, count = 0;
  size_t room() const { return N - count; }
  void push(uint8_t b) { buf[(head + count++) % N] = b; }
  uint8_t front() const { return buf[head]; }
  void pop(size_t n) {
    head = (head + n) % N;
    count -= n;
  }
  size_t contiguous() const { return count < N - head ? count : N - head; }
};

struct EmuHal : Hal {
  uint64_t t0_ns = now_ns();
  Ring<256> tx;  // the board's TX buffer
  int16_t channel[kChannels] = {0, 0, 0, 0, 0};
  bool changed = true;

  void set_channel(uint8_t ch, uint16_t counts, bool reverse) override {
    if (ch >= kChannels) return;
    const int16_t v = (int16_t)(reverse ? -(int)counts : (int)counts);
    if (channel[ch] != v) changed = true;
    channel[ch] = v;
  }
  uint64_t elapsed_us() const { return (now_ns() - t0_ns) / 1000; }
  uint32_t millis() override { return (uint32_t)(elapsed_us() / 1000); }
  uint8_t tx_write(const uint8_t* data, uint8_t len) override {
    uint8_t n = 0;
    while (n < len && tx.room() > 0) tx.push(data[n++]);
    return n;
  }
  uint8_t tx_free() override { return tx.room() > 255 ? 255 : (uint8_t)tx.room(); }
};

int open_pty(std::string& path, int& slave_keep) {
  const int m = posix_openpt(O_RDWR | O_NOCTTY);
  if (m < 0 || grantpt(m) != 0 || unlockpt(m) != 0) return -1;
  const char* name = ptsname(m);
  if (!name) return -1;
  path = name;
  // Hold the slave open so the master never sees a hang-up while the host reconnects, and
  // make it raw (no echo, no line editing) like a USB serial port.
  slave_keep = open(name, O_RDWR | O_NOCTTY);
  if (slave_keep >= 0) {
    termios t;
    if (tcgetattr(slave_keep, &t) == 0) {
      cfmakeraw(&t);
      tcsetattr(slave_keep, TCSANOW, &t);
    }
  }
  fcntl(m, F_SETFL, fcntl(m, F_GETFL) | O_NONBLOCK);
  return m;
}

int open_control(const std::string& path) {
  const int s = socket(AF_UNIX, SOCK_STREAM, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (s < 0 || path.size() >= sizeof addr.sun_path) return -1;
  strcpy(addr.sun_path, path.c_str());
  unlink(path.c_str());
  if (bind(s, (sockaddr*)&addr, sizeof addr) != 0 || listen(s, 8) != 0) return -1;
  fcntl(s, F_SETFL, fcntl(s, F_GETFL) | O_NONBLOCK);
  return s;
}

struct Client {
  int fd;
  std::string in;
};

}  // namespace

int main(int argc, char** argv) {
  const Options opt = parse(argc, argv);
  prctl(PR_SET_PDEATHSIG, SIGTERM);  // never outlive the process that started us
  prctl(PR_SET_TIMERSLACK, 1UL);      // byte pacing sleeps ~10-90 us: the default 50 us slack would add up
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  signal(SIGPIPE, SIG_IGN);

  std::string pty_path;
  int slave_keep = -1;
  const int master = open_pty(pty_path, slave_keep);
  if (master < 0) {
    fprintf(stderr, "pentabot-emulator: cannot open a pseudo-terminal: %s\n", strerror(errno));
    return 1;
  }
  if (!opt.link.empty()) {
    unlink(opt.link.c_str());
    if (symlink(pty_path.c_str(), opt.link.c_str()) != 0) fprintf(stderr, "pentabot-emulator: cannot link %s\n", opt.link.c_str());
  }
  const int ctl = opt.control.empty() ? -1 : open_control(opt.control);
  if (!opt.control.empty() && ctl < 0) {
    fprintf(stderr, "pentabot-emulator: cannot listen on %s: %s\n", opt.control.c_str(), strerror(errno));
    return 1;
  }
  FILE* log = nullptr;
  if (!opt.duty_log.empty()) {
    log = fopen(opt.duty_log.c_str(), "w");
    if (!log) {
      fprintf(stderr, "pentabot-emulator: cannot write %s: %s\n", opt.duty_log.c_str(), strerror(errno));
      return 1;
    }
    fprintf(log, "t_s,d0,d1,d2,d3,d4,faults\n");
  }

  EmuHal hal;
  Core core(hal);
  core.begin(proto::reset_cause::kPowerOn);
  if (opt.report_as) core.report_as((uint8_t)opt.report_major, (uint8_t)opt.report_minor, opt.report_hash);
  printf("%s\n", pty_path.c_str());
  fflush(stdout);
  fprintf(stderr, "pentabot-emulator: board on %s (baud %ld%s, drop %g, corrupt %g, seed %llu)\n", pty_path.c_str(),
          opt.baud, opt.baud ? "" : " = unpaced", opt.drop_rate, opt.corrupt_rate, (unsigned long long)opt.seed);

  Rng rng{opt.seed * 0x2545F4914F6CDD1DULL + 1};
  const uint64_t byte_ns = opt.baud > 0 ? 10ULL * 1000000000ULL / (uint64_t)opt.baud : 0;  // 8N1: 10 bits
  // Host -> board bytes waiting for their paced arrival; the board's RX ring is 256 bytes.
  Ring<256> rx;
  std::vector<uint64_t> rx_due;  // arrival time of the bytes in rx, by position
  rx_due.resize(256);
  uint64_t rx_next_ns = 0, tx_next_ns = 0;
  bool tx_idle = true;
  long pending_stall_ms = 0;
  bool scheduled_stall_done = opt.stall_at_ms < 0;
  std::vector<Client> clients;
  uint8_t buf[4096];
  const uint64_t hw_wdt_us = (uint64_t)opt.hw_watchdog_ms * 1000;

  while (!g_stop) {
    const uint64_t loop_start = now_ns();
    // 1. bytes from the host: fault injection, then pacing into the RX ring.
    const ssize_t got = read(master, buf, sizeof buf);
    for (ssize_t i = 0; i < got; ++i) {
      uint8_t b = buf[i];
      if (opt.drop_rate > 0 && rng.uniform() < opt.drop_rate) continue;
      if (opt.corrupt_rate > 0 && rng.uniform() < opt.corrupt_rate) b ^= (uint8_t)(1u << (rng.next() % 8));
      if (byte_ns == 0) {
        core.feed_byte(b);
        continue;
      }
      if (rx.room() == 0) {
        core.note_rx_overrun();
        continue;
      }
      rx_next_ns = (rx_next_ns > loop_start ? rx_next_ns : loop_start) + byte_ns;
      rx_due[(rx.head + rx.count) % 256] = rx_next_ns;
      rx.push(b);
    }
    // 2. paced bytes whose time has come reach the core.
    const uint64_t t_rx = now_ns();
    while (rx.count > 0 && rx_due[rx.head] <= t_rx) {
      const uint8_t b = rx.front();
      rx.pop(1);
      core.feed_byte(b);
    }
    // 3. the firmware's loop body.
    core.poll();
    // 4. the duty log records every change of applied duty, before any reply leaves.
    if (hal.changed) {
      hal.changed = false;
      if (log) {
        fprintf(log, "%.6f", (double)hal.elapsed_us() * 1e-6);
        for (uint8_t ch = 0; ch < kChannels; ++ch) fprintf(log, ",%d", (int)core.applied(ch));
        fprintf(log, ",%u\n", (unsigned)core.faults());
        fflush(log);
      }
    }
    // 5. board -> host bytes, paced like a UART.
    const uint64_t t_tx = now_ns();
    if (hal.tx.count > 0) {
      size_t n = hal.tx.contiguous();
      if (byte_ns > 0) {
        // tx_next_ns: when the next byte has been fully shifted out. An idle line starts now.
        if (tx_idle && tx_next_ns < t_tx + byte_ns) tx_next_ns = t_tx + byte_ns;
        const size_t due = tx_next_ns <= t_tx ? (size_t)((t_tx - tx_next_ns) / byte_ns) + 1 : 0;
        if (n > due) n = due;
      }
      tx_idle = false;
      if (n > 0) {
        const ssize_t w = write(master, hal.tx.buf + hal.tx.head, n);
        if (w > 0) {
          hal.tx.pop((size_t)w);
          tx_next_ns += (uint64_t)w * byte_ns;
        }
      }
    }
    if (hal.tx.count == 0) tx_idle = true;
    // 6. control socket: queries of the applied duties, runtime stalls.
    if (ctl >= 0) {
      const int c = accept(ctl, nullptr, nullptr);
      if (c >= 0) {
        fcntl(c, F_SETFL, fcntl(c, F_GETFL) | O_NONBLOCK);
        clients.push_back({c, {}});
      }
      for (size_t i = 0; i < clients.size();) {
        Client& cl = clients[i];
        const ssize_t r = read(cl.fd, buf, sizeof buf);
        bool closed = r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK);
        if (r > 0) cl.in.append((const char*)buf, (size_t)r);
        size_t nl;
        while ((nl = cl.in.find('\n')) != std::string::npos) {
          const std::string line = cl.in.substr(0, nl);
          cl.in.erase(0, nl + 1);
          char out[160];
          if (line == "duties") {
            snprintf(out, sizeof out, "%llu %d %d %d %d %d %u\n", (unsigned long long)hal.elapsed_us(), core.applied(0),
                     core.applied(1), core.applied(2), core.applied(3), core.applied(4), (unsigned)core.faults());
          } else if (line == "epoch") {  // CLOCK_MONOTONIC ns at emulator time 0 (same clock as the host's)
            snprintf(out, sizeof out, "%llu\n", (unsigned long long)hal.t0_ns);
          } else if (line.rfind("stall ", 0) == 0) {
            pending_stall_ms = atol(line.c_str() + 6);
            snprintf(out, sizeof out, "ok\n");
          } else if (line == "quit") {
            g_stop = 1;
            snprintf(out, sizeof out, "ok\n");
          } else {
            snprintf(out, sizeof out, "error unknown request\n");
          }
          if (write(cl.fd, out, strlen(out)) < 0) closed = true;
        }
        if (closed) {
          close(cl.fd);
          clients.erase(clients.begin() + (long)i);
        } else {
          ++i;
        }
      }
    }
    // 7. stalls: the loop hangs, as a firmware bug would; the core notices afterwards.
    if (!scheduled_stall_done && hal.elapsed_us() >= (uint64_t)opt.stall_at_ms * 1000) {
      scheduled_stall_done = true;
      pending_stall_ms += opt.stall_ms;
    }
    if (pending_stall_ms > 0) {
      const long ms = pending_stall_ms;
      pending_stall_ms = 0;
      timespec ts{ms / 1000, (ms % 1000) * 1000000L};
      while (nanosleep(&ts, &ts) != 0 && errno == EINTR && !g_stop) {
      }
    }
    const uint64_t loop_us = (now_ns() - loop_start) / 1000;
    core.note_loop_time_us((uint32_t)(loop_us > 0xFFFFFFFFULL ? 0xFFFFFFFFULL : loop_us));
    if (hw_wdt_us > 0 && (loop_us >= hw_wdt_us || !core.healthy())) {
      fprintf(stderr, "pentabot-emulator: hardware watchdog reset after a %llu us loop pass\n", (unsigned long long)loop_us);
      core.begin(proto::reset_cause::kWatchdog);
      if (opt.report_as) core.report_as((uint8_t)opt.report_major, (uint8_t)opt.report_minor, opt.report_hash);
      rx.pop(rx.count);
    }
    // 8. sleep until the next paced byte, new input, or 1 ms (the poll period of the watchdog).
    uint64_t wait_ns = 1000000;
    const uint64_t t = now_ns();
    if (rx.count > 0) wait_ns = rx_due[rx.head] > t ? rx_due[rx.head] - t : 0;
    if (hal.tx.count > 0) {
      const uint64_t tw = byte_ns == 0 ? 0 : (tx_next_ns > t ? tx_next_ns - t : 0);
      if (tw < wait_ns) wait_ns = tw;
    }
    if (wait_ns > 0) {
      pollfd fds[2] = {{master, POLLIN, 0}, {ctl, POLLIN, 0}};
      const timespec to{(time_t)(wait_ns / 1000000000ULL), (long)(wait_ns % 1000000000ULL)};
      ppoll(fds, ctl >= 0 ? 2 : 1, &to, nullptr);
    }
  }
  for (uint8_t ch = 0; ch < kChannels; ++ch) hal.set_channel(ch, 0, false);
  if (g_stop > 1) fprintf(stderr, "pentabot-emulator: stopped by signal %d, coils off\n", (int)g_stop);
  if (log) fclose(log);
  for (Client& cl : clients) close(cl.fd);
  if (ctl >= 0) {
    close(ctl);
    unlink(opt.control.c_str());
  }
  if (!opt.link.empty()) unlink(opt.link.c_str());
  if (slave_keep >= 0) close(slave_keep);
  close(master);
  return 0;
}
