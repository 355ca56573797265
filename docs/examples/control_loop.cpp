// A C++ control loop talking to `fusion run --log - --out -` over two pipes.
//
// The robot writes its records as JSON lines on fusion's stdin (the log format of
// docs/formats.md), closes each control cycle with a `sync` record, and reads the cycle's
// estimate line from fusion's stdout. Here the robot's drivers are stood in for by a log
// file, replayed one control cycle (the lines that share one `t`) at a time.
//
//   g++ -std=c++17 -O2 -Wall -o control_loop docs/examples/control_loop.cpp
//   ./control_loop robot.jsonl .venv/bin/fusion run --map MAP.yaml --log - --out -
//
// Prints one line per estimate on stdout, `t x y theta mode action` (`action` is `turn`
// while the engine asks the robot to stop and look around, else `go`), and the round
// trip figures on stderr. POSIX only (fork, exec, pipe, poll); no JSON library needed.

#include <poll.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

// One estimate line, the keys a control loop acts on.
struct Estimate {
  double t = 0.0;
  double x = 0.0, y = 0.0, theta = 0.0;
  std::string mode;
  bool look_around = false;  // "request": "look_around": stop and turn in place
  bool lost = false;
};

// The text right after `"key"` and its colon, or nullptr.
const char* after_key(const std::string& line, const char* key) {
  const std::string quoted = std::string("\"") + key + "\"";
  std::size_t at = line.find(quoted);
  if (at == std::string::npos) return nullptr;
  const char* p = line.c_str() + at + quoted.size();
  while (*p == ' ' || *p == ':') ++p;
  return p;
}

double number_at(const std::string& line, const char* key) {
  const char* p = after_key(line, key);
  if (p == nullptr) throw std::runtime_error(std::string("no \"") + key + "\" in: " + line);
  return std::strtod(p, nullptr);
}

std::string string_at(const std::string& line, const char* key) {
  const char* p = after_key(line, key);
  if (p == nullptr || *p != '"') return "";
  const char* end = std::strchr(p + 1, '"');
  return end == nullptr ? "" : std::string(p + 1, end);
}

Estimate parse_estimate(const std::string& line) {
  Estimate e;
  e.t = number_at(line, "t");
  const char* p = after_key(line, "pose");
  if (p == nullptr || *p != '[') throw std::runtime_error("no pose in: " + line);
  char* end = nullptr;
  e.x = std::strtod(p + 1, &end);
  e.y = std::strtod(end + 1, &end);
  e.theta = std::strtod(end + 1, &end);
  e.mode = string_at(line, "mode");
  e.look_around = string_at(line, "request") == "look_around";
  e.lost = line.find("\"lost\":true") != std::string::npos;
  return e;
}

// Every number with 17 significant digits: the engine reads back the exact double.
std::string sync_record(double t) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "{\"t\":%.17g,\"type\":\"sync\"}\n", t);
  return buf;
}

// `fusion run` as a child process: its stdin and stdout are our two pipes (its stderr,
// the summary line and any warnings, is ours).
class FusionLink {
 public:
  explicit FusionLink(char** argv) {
    int to_child[2], from_child[2];
    if (pipe(to_child) != 0 || pipe(from_child) != 0) throw std::runtime_error("pipe failed");
    pid_ = fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      dup2(to_child[0], STDIN_FILENO);
      dup2(from_child[1], STDOUT_FILENO);
      close(to_child[0]); close(to_child[1]); close(from_child[0]); close(from_child[1]);
      execvp(argv[0], argv);
      std::perror("exec fusion");
      _exit(127);
    }
    close(to_child[0]);
    close(from_child[1]);
    to_ = to_child[1];
    from_ = from_child[0];
  }

  FusionLink(const FusionLink&) = delete;
  FusionLink& operator=(const FusionLink&) = delete;

  ~FusionLink() {
    if (to_ >= 0) close(to_);
    if (from_ >= 0) close(from_);
    if (pid_ > 0) waitpid(pid_, nullptr, 0);
  }

  // Write whole lines; a line is a record only once its '\n' is written.
  void send(const std::string& text) {
    std::size_t done = 0;
    while (done < text.size()) {
      ssize_t n = write(to_, text.data() + done, text.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) throw std::runtime_error("fusion run closed its input");
      done += static_cast<std::size_t>(n);
    }
  }

  // The next estimate line, waiting at most timeout_ms (false on timeout or end).
  bool receive(std::string& line, int timeout_ms) {
    for (;;) {
      std::size_t nl = pending_.find('\n');
      if (nl != std::string::npos) {
        line = pending_.substr(0, nl);
        pending_.erase(0, nl + 1);
        return true;
      }
      pollfd fd{from_, POLLIN, 0};
      int ready = poll(&fd, 1, timeout_ms);
      if (ready < 0 && errno == EINTR) continue;
      if (ready <= 0) return false;
      char buf[65536];
      ssize_t n = read(from_, buf, sizeof buf);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) return false;
      pending_.append(buf, static_cast<std::size_t>(n));
    }
  }

  // End of input: fusion completes the last cycle, prints its summary and exits (every
  // estimate is read by then; one it still wrote would fail on the closed pipe).
  int finish() {
    close(to_);
    to_ = -1;
    close(from_);
    from_ = -1;
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
  }

 private:
  pid_t pid_ = -1;
  int to_ = -1;
  int from_ = -1;
  std::string pending_;
};

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  std::size_t i = static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5);
  return v[std::min(i, v.size() - 1)];
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s ROBOT.jsonl FUSION-COMMAND...\n", argv[0]);
    return 2;
  }
  signal(SIGPIPE, SIG_IGN);  // a dead child is an error from write(), not a signal
  std::ifstream robot(argv[1]);
  if (!robot) {
    std::fprintf(stderr, "%s: cannot read\n", argv[1]);
    return 2;
  }
  FusionLink fusion(argv + 2);
  std::vector<double> round_trip_ms;
  double first_ms = -1.0;

  // One control cycle: the records the robot produced, then a sync at the cycle's time;
  // each odometry record among them makes one estimate.
  auto cycle = [&](const std::string& records, double t, int odometry) {
    fusion.send(records);
    auto start = std::chrono::steady_clock::now();
    fusion.send(sync_record(t));
    for (int i = 0; i < odometry; ++i) {
      // the first estimate waits for fusion's start-up (imports, the engine's warm-up)
      std::string line;
      if (!fusion.receive(line, first_ms < 0.0 ? 300000 : 10000)) {
        throw std::runtime_error("no estimate in time");
      }
      double ms = std::chrono::duration<double, std::milli>(
          std::chrono::steady_clock::now() - start).count();
      if (first_ms < 0.0) {
        first_ms = ms;
      } else {
        round_trip_ms.push_back(ms);
      }
      Estimate e = parse_estimate(line);
      // The control loop acts here: turn in place while the engine looks around.
      const char* action = e.look_around ? "turn" : "go";
      std::printf("%.17g %.17g %.17g %.17g %s %s\n", e.t, e.x, e.y, e.theta, e.mode.c_str(),
                  action);
    }
  };

  std::string line, records;
  double t = 0.0;
  int odometry = 0;
  try {
    while (std::getline(robot, line)) {
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
      double lt = number_at(line, "t");
      if (!records.empty() && lt != t) {
        cycle(records, t, odometry);
        records.clear();
        odometry = 0;
      }
      t = lt;
      records += line + "\n";
      odometry += string_at(line, "type") == "odometry";
    }
    if (!records.empty()) cycle(records, t, odometry);
  } catch (const std::exception& err) {
    std::fprintf(stderr, "control_loop: %s\n", err.what());
    fusion.finish();
    return 1;
  }
  int status = fusion.finish();
  std::fprintf(stderr, "first estimate after %.0f ms (start-up); round trip sync -> "
               "estimate over the next %zu: median %.2f ms, p99 %.2f ms\n", first_ms,
               round_trip_ms.size(), percentile(round_trip_ms, 0.5),
               percentile(round_trip_ms, 0.99));
  return status;
}
