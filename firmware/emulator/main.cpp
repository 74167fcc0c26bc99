// The firmware emulator: the portable core behind a pseudo-terminal, with byte pacing, fault
// injection, stalls, a duty log and a UNIX-socket query of the applied duties.
//
//   pentabot-emulator [--baud N] [--drop-rate P] [--corrupt-rate P] [--seed S]
//                     [--stall-at-ms T --stall-ms M] [--duty-log PATH] [--control PATH]
//                     [--hw-watchdog-ms N] [--link PATH] [--report-spec MAJOR.MINOR:HEXHASH]
// First line of stdout: the pty device path to open like a board (e.g. /dev/pts/7).
// Control socket protocol (one line per request): "duties" -> "t_us d0 d1 d2 d3 d4 faults",
// "epoch" -> CLOCK_MONOTONIC ns at emulator time 0,
// "stall MS" -> "ok" (the next loop pass sleeps MS ms), "quit" -> "ok" and exit. A request
// line longer than 256 bytes gets "error line too long" and the connection is closed.
// The duty log has one row per change of the applied duties (every command that changed
// one, every trip, and the coils-off row at exit), stamped when it happened.
// Between events the emulator sleeps (ppoll) until the next byte is due, the next watchdog or
// telemetry deadline, new input, or a scheduled stall: an idle emulator uses no CPU to speak of.
// Replies the pty cannot take (a host that does not read) wait for it to drain (POLLOUT), so a
// stalled host never makes the emulator spin.
// --link and --control replace only what a previous emulator left there (a symlink, a socket);
// an existing regular file or anything else at those paths is refused, never deleted.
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
#include <sys/stat.h>
#include <sys/un.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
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
  int16_t channel[kChannels] = {0, 0, 0, 0, 0};  // what the emulated bridges drive now
  bool changed = true;  // channel[] changed since the duty log's last row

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

constexpr size_t kMaxRequestBytes = 256;  // a control request line longer than this is refused

[[noreturn]] void fail(const std::string& msg) {
  fprintf(stderr, "pentabot-emulator: %s\n", msg.c_str());
  exit(2);
}

// Make room for a symlink or socket at `path`: remove what an earlier emulator left (a
// symlink for --link, a socket for --control), refuse anything else with a clear message.
void clear_stale(const std::string& path, const char* option, mode_t kind) {
  struct stat st;
  if (lstat(path.c_str(), &st) != 0) return;  // nothing there
  if ((st.st_mode & S_IFMT) != kind) {
    fail(std::string(option) + " " + path + " exists and is not a " + (kind == S_IFLNK ? "symlink" : "socket") +
         " an earlier emulator left: refusing to replace it; pass a path that does not exist");
  }
  unlink(path.c_str());
}

int open_control(const std::string& path) {
  sockaddr_un addr{};
  if (path.size() >= sizeof addr.sun_path) {
    fail("--control " + path + " is " + std::to_string(path.size()) + " bytes long; a UNIX socket name allows at most " +
         std::to_string(sizeof addr.sun_path - 1) + ": pass a shorter path");
  }
  clear_stale(path, "--control", S_IFSOCK);
  const int s = socket(AF_UNIX, SOCK_STREAM, 0);
  if (s < 0) fail(std::string("cannot create a socket: ") + strerror(errno));
  addr.sun_family = AF_UNIX;
  memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  if (bind(s, (sockaddr*)&addr, sizeof addr) != 0 || listen(s, 8) != 0) {
    fail("cannot listen on " + path + ": " + strerror(errno));
  }
  fcntl(s, F_SETFL, fcntl(s, F_GETFL) | O_NONBLOCK);
  return s;
}

struct Client {
  int fd;
  std::string in;      // bytes not yet answered
  size_t scanned = 0;  // in[0 .. scanned) holds no newline: never searched twice
};

// The emulated board and its host-side plumbing; run() is the loop, one job per method.
class Emulator {
 public:
  explicit Emulator(const Options& opt) : opt_(opt), rng_{opt.seed * 0x2545F4914F6CDD1DULL + 1} {
    byte_ns_ = opt.baud > 0 ? 10ULL * 1000000000ULL / (uint64_t)opt.baud : 0;  // 8N1: 10 bits
    rx_due_.resize(256);
    scheduled_stall_done_ = opt.stall_at_ms < 0;
    hw_wdt_us_ = (uint64_t)opt.hw_watchdog_ms * 1000;
  }

  int open_endpoints();
  void boot(uint8_t reset_cause);
  void run();
  void shut_down(int signal_number);

 private:
  void read_host(uint64_t t_ns);
  void feed(uint8_t b);
  void deliver_due_bytes(uint64_t t_ns);
  void log_if_changed();
  void write_host(uint64_t t_ns);
  void serve_control();
  bool answer(Client& cl, const std::string& line);
  void stall_if_due();
  void check_hw_watchdog(uint64_t loop_us);
  void sleep_until_next_event();

  const Options& opt_;
  Rng rng_;
  EmuHal hal_;
  Core core_{hal_};
  int master_ = -1, slave_keep_ = -1, ctl_ = -1;
  std::string pty_path_;
  FILE* log_ = nullptr;
  uint64_t byte_ns_ = 0;
  Ring<256> rx_;                  // host -> board bytes waiting for their paced arrival
  std::vector<uint64_t> rx_due_;  // arrival time of the bytes in rx_, by position
  uint64_t rx_next_ns_ = 0, tx_next_ns_ = 0;
  bool tx_idle_ = true;
  bool tx_blocked_ = false;  // the pty took no more bytes (a host that does not read): wait for POLLOUT
  bool rx_dropping_ = false;  // the ring was full for the last byte: one overrun per run
  long pending_stall_ms_ = 0;
  bool scheduled_stall_done_ = true;
  uint64_t hw_wdt_us_ = 0;
  std::vector<Client> clients_;
  uint8_t buf_[4096];
};

int Emulator::open_endpoints() {
  master_ = open_pty(pty_path_, slave_keep_);
  if (master_ < 0) {
    fprintf(stderr, "pentabot-emulator: cannot open a pseudo-terminal: %s\n", strerror(errno));
    return 1;
  }
  if (!opt_.link.empty()) {
    clear_stale(opt_.link, "--link", S_IFLNK);
    if (symlink(pty_path_.c_str(), opt_.link.c_str()) != 0) {
      fail("cannot link " + opt_.link + " to " + pty_path_ + ": " + strerror(errno));
    }
  }
  if (!opt_.control.empty()) ctl_ = open_control(opt_.control);
  if (!opt_.duty_log.empty()) {
    log_ = fopen(opt_.duty_log.c_str(), "w");
    if (!log_) fail("cannot write " + opt_.duty_log + ": " + strerror(errno));
    fprintf(log_, "t_s,d0,d1,d2,d3,d4,faults\n");
  }
  printf("%s\n", pty_path_.c_str());
  fflush(stdout);
  fprintf(stderr, "pentabot-emulator: board on %s (baud %ld%s, drop %g, corrupt %g, seed %llu)\n", pty_path_.c_str(),
          opt_.baud, opt_.baud ? "" : " = unpaced", opt_.drop_rate, opt_.corrupt_rate, (unsigned long long)opt_.seed);
  return 0;
}

void Emulator::boot(uint8_t reset_cause) {
  core_.begin(reset_cause);
  if (opt_.report_as) core_.report_as((uint8_t)opt_.report_major, (uint8_t)opt_.report_minor, opt_.report_hash);
  log_if_changed();
}

// Every applied change gets its own row, stamped now: one per command that changed a duty.
void Emulator::log_if_changed() {
  if (!hal_.changed) return;
  hal_.changed = false;
  if (!log_) return;
  fprintf(log_, "%.6f", (double)hal_.elapsed_us() * 1e-6);
  for (uint8_t ch = 0; ch < kChannels; ++ch) fprintf(log_, ",%d", (int)hal_.channel[ch]);
  fprintf(log_, ",%u\n", (unsigned)core_.faults());
  fflush(log_);
}

void Emulator::feed(uint8_t b) {
  core_.feed_byte(b);
  log_if_changed();  // before any reply leaves (write_host runs later)
}

// Bytes from the host: fault injection, then pacing into the RX ring (or straight in).
void Emulator::read_host(uint64_t t_ns) {
  const ssize_t got = read(master_, buf_, sizeof buf_);
  for (ssize_t i = 0; i < got; ++i) {
    uint8_t b = buf_[i];
    if (opt_.drop_rate > 0 && rng_.uniform() < opt_.drop_rate) continue;
    if (opt_.corrupt_rate > 0 && rng_.uniform() < opt_.corrupt_rate) b ^= (uint8_t)(1u << (rng_.next() % 8));
    if (byte_ns_ == 0) {
      feed(b);
      continue;
    }
    if (rx_.room() == 0) {
      if (!rx_dropping_) core_.note_rx_overrun();  // a run of lost bytes is one event
      rx_dropping_ = true;
      continue;
    }
    rx_dropping_ = false;
    rx_next_ns_ = (rx_next_ns_ > t_ns ? rx_next_ns_ : t_ns) + byte_ns_;
    rx_due_[(rx_.head + rx_.count) % 256] = rx_next_ns_;
    rx_.push(b);
  }
}

// Paced bytes whose time has come reach the core, as a UART's receive interrupt would.
void Emulator::deliver_due_bytes(uint64_t t_ns) {
  while (rx_.count > 0 && rx_due_[rx_.head] <= t_ns) {
    const uint8_t b = rx_.front();
    rx_.pop(1);
    feed(b);
  }
}

// Board -> host bytes, paced like a UART: no byte leaves before its last bit would have.
void Emulator::write_host(uint64_t t_ns) {
  if (hal_.tx.count > 0) {
    size_t n = hal_.tx.contiguous();
    if (byte_ns_ > 0) {
      // tx_next_ns_: when the next byte has been fully shifted out. An idle line starts now.
      if (tx_idle_ && tx_next_ns_ < t_ns + byte_ns_) tx_next_ns_ = t_ns + byte_ns_;
      const size_t due = tx_next_ns_ <= t_ns ? (size_t)((t_ns - tx_next_ns_) / byte_ns_) + 1 : 0;
      if (n > due) n = due;
    }
    tx_idle_ = false;
    if (n > 0) {
      const ssize_t w = write(master_, hal_.tx.buf + hal_.tx.head, n);
      if (w > 0) {
        hal_.tx.pop((size_t)w);
        tx_next_ns_ += (uint64_t)w * byte_ns_;
      }
      tx_blocked_ = w < (ssize_t)n;  // full (or short): retrying before it drains would only spin
    }
  }
  if (hal_.tx.count == 0) {
    tx_idle_ = true;
    tx_blocked_ = false;
  }
}

// One request line; false when the client must be dropped.
bool Emulator::answer(Client& cl, const std::string& line) {
  char out[160];
  if (line == "duties") {
    snprintf(out, sizeof out, "%llu %d %d %d %d %d %u\n", (unsigned long long)hal_.elapsed_us(), core_.applied(0),
             core_.applied(1), core_.applied(2), core_.applied(3), core_.applied(4), (unsigned)core_.faults());
  } else if (line == "epoch") {  // CLOCK_MONOTONIC ns at emulator time 0 (same clock as the host's)
    snprintf(out, sizeof out, "%llu\n", (unsigned long long)hal_.t0_ns);
  } else if (line.rfind("stall ", 0) == 0) {
    pending_stall_ms_ = atol(line.c_str() + 6);
    snprintf(out, sizeof out, "ok\n");
  } else if (line == "quit") {
    g_stop = 1;
    snprintf(out, sizeof out, "ok\n");
  } else {
    snprintf(out, sizeof out, "error unknown request\n");
  }
  return write(cl.fd, out, strlen(out)) >= 0;
}

// The control socket: queries of the applied duties, runtime stalls. A line is searched for
// once (new bytes only), and one that grows past kMaxRequestBytes ends the connection.
void Emulator::serve_control() {
  if (ctl_ < 0) return;
  const int c = accept(ctl_, nullptr, nullptr);
  if (c >= 0) {
    fcntl(c, F_SETFL, fcntl(c, F_GETFL) | O_NONBLOCK);
    clients_.push_back({c, {}, 0});
  }
  for (size_t i = 0; i < clients_.size();) {
    Client& cl = clients_[i];
    const ssize_t r = read(cl.fd, buf_, sizeof buf_);
    bool closed = r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK);
    if (r > 0) cl.in.append((const char*)buf_, (size_t)r);
    size_t nl;
    while (!closed && (nl = cl.in.find('\n', cl.scanned)) != std::string::npos) {
      const std::string line = cl.in.substr(0, nl);
      cl.in.erase(0, nl + 1);
      cl.scanned = 0;
      if (line.size() > kMaxRequestBytes || !answer(cl, line)) closed = true;
    }
    cl.scanned = cl.in.size();
    if (!closed && cl.in.size() > kMaxRequestBytes) {
      const char* msg = "error line too long\n";
      if (write(cl.fd, msg, strlen(msg)) < 0) {
      }
      closed = true;
    }
    if (closed) {
      close(cl.fd);
      clients_.erase(clients_.begin() + (long)i);
    } else {
      ++i;
    }
  }
}

// Stalls: the loop hangs, as a firmware bug would; the core notices afterwards.
void Emulator::stall_if_due() {
  if (!scheduled_stall_done_ && hal_.elapsed_us() >= (uint64_t)opt_.stall_at_ms * 1000) {
    scheduled_stall_done_ = true;
    pending_stall_ms_ += opt_.stall_ms;
  }
  if (pending_stall_ms_ <= 0) return;
  const long ms = pending_stall_ms_;
  pending_stall_ms_ = 0;
  timespec ts{ms / 1000, (ms % 1000) * 1000000L};
  while (nanosleep(&ts, &ts) != 0 && errno == EINTR && !g_stop) {
  }
}

void Emulator::check_hw_watchdog(uint64_t loop_us) {
  if (hw_wdt_us_ == 0 || (loop_us < hw_wdt_us_ && core_.healthy())) return;
  fprintf(stderr, "pentabot-emulator: hardware watchdog reset after a %llu us loop pass\n", (unsigned long long)loop_us);
  boot(proto::reset_cause::kWatchdog);
  rx_.pop(rx_.count);
}

// Sleep until the next paced byte, the core's next deadline, a scheduled stall, or input.
void Emulator::sleep_until_next_event() {
  const uint64_t t = now_ns();
  uint64_t wait_ns = 1000000000ULL;  // nothing scheduled: wake at least once a second
  const uint32_t due_ms = core_.ms_until_due(hal_.millis());
  if (due_ms != 0xFFFFFFFFu) {
    // The core's clock is whole milliseconds since t0: wake just after the tick it waits for.
    const uint64_t tick_ns = ((uint64_t)(hal_.millis() + due_ms)) * 1000000ULL + hal_.t0_ns + 1000;
    wait_ns = tick_ns > t ? tick_ns - t : 0;
  }
  if (rx_.count > 0) wait_ns = std::min<uint64_t>(wait_ns, rx_due_[rx_.head] > t ? rx_due_[rx_.head] - t : 0);
  // TX pending: wake when the next byte is due, or (the pty full) when the host has read some
  if (hal_.tx.count > 0 && !tx_blocked_)
    wait_ns = std::min<uint64_t>(wait_ns, byte_ns_ == 0 || tx_next_ns_ <= t ? 0 : tx_next_ns_ - t);
  if (!scheduled_stall_done_) {
    const uint64_t at = hal_.t0_ns + (uint64_t)opt_.stall_at_ms * 1000000ULL;
    wait_ns = std::min<uint64_t>(wait_ns, at > t ? at - t : 0);
  }
  if (wait_ns == 0) return;
  std::vector<pollfd> fds{{master_, (short)(POLLIN | (tx_blocked_ ? POLLOUT : 0)), 0}};
  if (ctl_ >= 0) fds.push_back({ctl_, POLLIN, 0});
  for (const Client& cl : clients_) fds.push_back({cl.fd, POLLIN, 0});
  const timespec to{(time_t)(wait_ns / 1000000000ULL), (long)(wait_ns % 1000000000ULL)};
  ppoll(fds.data(), fds.size(), &to, nullptr);
}

void Emulator::run() {
  while (!g_stop) {
    const uint64_t loop_start = now_ns();
    read_host(loop_start);
    deliver_due_bytes(now_ns());
    core_.poll();  // the firmware's loop body: watchdog, periodic telemetry
    log_if_changed();
    write_host(now_ns());
    serve_control();
    stall_if_due();
    const uint64_t loop_us = (now_ns() - loop_start) / 1000;
    core_.note_loop_time_us((uint32_t)(loop_us > 0xFFFFFFFFULL ? 0xFFFFFFFFULL : loop_us));
    log_if_changed();  // a loop overrun trips
    check_hw_watchdog(loop_us);
    sleep_until_next_event();
  }
}

// Coils off, and the duty log's last row says so; then every endpoint closed and removed.
void Emulator::shut_down(int signal_number) {
  for (uint8_t ch = 0; ch < kChannels; ++ch) hal_.set_channel(ch, 0, false);
  log_if_changed();
  if (signal_number > 1) fprintf(stderr, "pentabot-emulator: stopped by signal %d, coils off\n", signal_number);
  if (log_) fclose(log_);
  for (Client& cl : clients_) close(cl.fd);
  if (ctl_ >= 0) {
    close(ctl_);
    unlink(opt_.control.c_str());
  }
  if (!opt_.link.empty()) unlink(opt_.link.c_str());
  if (slave_keep_ >= 0) close(slave_keep_);
  close(master_);
}

}  // namespace

int main(int argc, char** argv) {
  const Options opt = parse(argc, argv);
  prctl(PR_SET_PDEATHSIG, SIGTERM);  // never outlive the process that started us
  prctl(PR_SET_TIMERSLACK, 1UL);      // byte pacing sleeps ~10-90 us: the default 50 us slack would add up
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  signal(SIGPIPE, SIG_IGN);
  static Emulator emu(opt);
  const int rc = emu.open_endpoints();
  if (rc != 0) return rc;
  emu.boot(proto::reset_cause::kPowerOn);
  emu.run();
  emu.shut_down((int)g_stop);
  return 0;
}
