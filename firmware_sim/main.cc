// firmware_sim: the simulated dVRK behind a sawSocketStreamer emulation (DESIGN B4).
//
//   firmware_sim --udp HOST:PORT [--config FILE] [--seed S]
//                [--drop P] [--duplicate P] [--reorder P]
//                [--command-drop P] [--command-duplicate P] [--command-reorder P]
//
// Runs a 1 kHz loop on the steady clock until SIGTERM/SIGINT, then prints one JSON line with
// the datagram counts on stdout and exits 0. Logs go to stderr.
#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "firmware_sim/udp_streamer.h"
#include "robot_io/robot_io_config.h"
#include "robot_io/sim_robot_io.h"

namespace {

using needlepick::Status;

constexpr std::string_view kUsage =
    "usage: firmware_sim --udp HOST:PORT [--config FILE] [--seed S]\n"
    "                    [--drop P] [--duplicate P] [--reorder P]\n"
    "                    [--command-drop P] [--command-duplicate P] [--command-reorder P]\n"
    "\n"
    "The simulated dVRK PSM behind a sawSocketStreamer emulation: listens for CRTK commands\n"
    "(servo_jp, move_jp, jaw/servo_jp, hold, state_command) as JSON datagrams on HOST:PORT and\n"
    "streams measured_js, setpoint_js, measured_cp, setpoint_cp, jaw/measured_js and\n"
    "operating_state every 10 ms to the most recent sender. Runs until SIGTERM or SIGINT, then\n"
    "prints one JSON line of datagram counts on stdout.\n"
    "\n"
    "  --udp HOST:PORT   address to listen on (PORT 0 picks a free port, logged on stderr)\n"
    "  --config FILE     firmware_sim configuration (default: config/firmware_sim.json)\n"
    "  --seed S          seed of the simulation and of the fault injection (default 1)\n"
    "  --drop P          probability of dropping each sent datagram (default 0)\n"
    "  --duplicate P     probability of sending a datagram twice (default 0)\n"
    "  --reorder P       probability of delaying a datagram by one stream period, so that it\n"
    "                    arrives after newer ones (default 0)\n"
    "  --command-drop P, --command-duplicate P, --command-reorder P\n"
    "                    the same for each received command datagram: ignore it, apply it\n"
    "                    twice, or apply it after the next command (default 0)\n";

constexpr auto kTick = std::chrono::milliseconds(1);
constexpr auto kLogPeriod = std::chrono::seconds(5);
// The simulated arm and its PC side are both this process, so a stall of the process (a loaded
// host, a sanitizer build) must not look like a silent PC to the simulated 30 ms watchdog:
// simulated time advances in 1 ms steps only, catching up at most this much at once; beyond it
// the simulated clock falls behind the steady clock (the run goes slower than real time)
// instead of jumping.
constexpr auto kMaxCatchUp = std::chrono::milliseconds(50);

// Lock-free, so setting it from a signal handler is well defined.
std::atomic<bool> g_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free);

extern "C" void on_signal(int) { g_stop.store(true); }

struct Options {
  needlepick::UdpStreamerConfig streamer;
  needlepick::SimRobotIoConfig sim;
  bool help = false;
};

class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

template <typename T>
T parse_number(std::string_view text, std::string_view flag) {
  T value{};
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (ec != std::errc{} || end != text.data() + text.size()) {
    throw UsageError(std::string(flag) + ": '" + std::string(text) + "' is not a number");
  }
  return value;
}

double parse_probability(std::string_view text, std::string_view flag) {
  const double p = parse_number<double>(text, flag);
  if (!(p >= 0.0 && p <= 1.0)) throw UsageError(std::string(flag) + " must be within [0, 1]");
  return p;
}

void parse_host_port(std::string_view text, needlepick::UdpStreamerConfig& cfg) {
  const std::size_t colon = text.rfind(':');
  if (colon == std::string_view::npos || colon == 0) {
    throw UsageError("--udp expects HOST:PORT, got '" + std::string(text) + "'");
  }
  std::string_view host = text.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);  // [::1]:48051
  }
  const int port = parse_number<int>(text.substr(colon + 1), "--udp port");
  if (port < 0 || port > 65535) throw UsageError("--udp port must be within 0..65535");
  cfg.host = std::string(host);
  cfg.port = port;
}

Options parse_options(const std::vector<std::string_view>& args) {
  Options o;
  o.sim.config_file = needlepick::default_firmware_sim_config_path();
  bool have_udp = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string_view flag = args[i];
    if (flag == "--help" || flag == "-h") {
      o.help = true;
      return o;
    }
    if (i + 1 >= args.size())
      throw UsageError("unknown option or missing value: " + std::string(flag));
    const std::string_view value = args[++i];
    if (flag == "--udp") {
      parse_host_port(value, o.streamer);
      have_udp = true;
    } else if (flag == "--config") {
      o.sim.config_file = std::filesystem::path(std::string(value));
    } else if (flag == "--seed") {
      o.sim.seed = parse_number<std::uint64_t>(value, flag);
      o.streamer.seed = o.sim.seed;
    } else if (flag == "--drop") {
      o.streamer.drop_probability = parse_probability(value, flag);
    } else if (flag == "--duplicate") {
      o.streamer.duplicate_probability = parse_probability(value, flag);
    } else if (flag == "--reorder") {
      o.streamer.reorder_probability = parse_probability(value, flag);
    } else if (flag == "--command-drop") {
      o.streamer.command_drop_probability = parse_probability(value, flag);
    } else if (flag == "--command-duplicate") {
      o.streamer.command_duplicate_probability = parse_probability(value, flag);
    } else if (flag == "--command-reorder") {
      o.streamer.command_reorder_probability = parse_probability(value, flag);
    } else {
      throw UsageError("unknown option " + std::string(flag));
    }
  }
  if (!have_udp) throw UsageError("--udp HOST:PORT is required");
  return o;
}

int print_error(std::string_view code, const std::string& message, int exit_code) {
  const nlohmann::json out = {{"error", {{"code", code}, {"message", message}}}};
  std::cout << out.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) << std::endl;
  std::cerr << "firmware_sim: " << message << "\n";
  return exit_code;
}

nlohmann::json summary(const needlepick::UdpStreamerCounters& c, double uptime_s) {
  return {{"datagrams_received", c.datagrams_received},
          {"commands_applied", c.commands_applied},
          {"commands_refused", c.commands_refused},
          {"datagrams_rejected", c.datagrams_rejected},
          {"datagrams_sent", c.datagrams_sent},
          {"send_errors", c.send_errors},
          {"receive_errors", c.receive_errors},
          {"injected_drops", c.injected_drops},
          {"injected_duplicates", c.injected_duplicates},
          {"injected_reorders", c.injected_reorders},
          {"injected_command_drops", c.injected_command_drops},
          {"injected_command_duplicates", c.injected_command_duplicates},
          {"injected_command_reorders", c.injected_command_reorders},
          {"robot_errors", c.robot_errors},
          {"encode_errors", c.encode_errors},
          {"uptime_s", uptime_s}};
}

int run(const Options& o) {
  std::unique_ptr<needlepick::SimRobotIo> robot = needlepick::make_sim_robot_io(o.sim);
  if (Status s = robot->configure(); !s) {
    return print_error(needlepick::status_slug(s.code()), "configure: " + s.message(), 1);
  }
  if (Status s = robot->activate(); !s) {
    return print_error(needlepick::status_slug(s.code()), "activate: " + s.message(), 1);
  }
  needlepick::UdpStreamer streamer(*robot, o.streamer);
  if (Status s = streamer.open(); !s) {
    return print_error(needlepick::status_slug(s.code()), s.message(), 1);
  }
  std::cerr << "firmware_sim: listening on udp " << o.streamer.host << ":" << streamer.local_port()
            << " (seed " << o.sim.seed << ", config " << o.sim.config_file.string() << ")\n";

  std::signal(SIGTERM, on_signal);
  std::signal(SIGINT, on_signal);

  // The arm runs on this clock; absolute deadlines keep the 1 kHz rate free of drift.
  const needlepick::SteadyClock clock;
  auto deadline = std::chrono::steady_clock::now();
  needlepick::Timestamp next_log = kLogPeriod;
  needlepick::Timestamp sim_now{0};
  needlepick::Duration behind{0};  // how far simulated time has fallen behind the steady clock
  std::uint64_t logged_received = 0;
  while (!g_stop.load()) {
    needlepick::Timestamp now = clock.now() - behind;
    if (now - sim_now > kMaxCatchUp) {
      behind += now - sim_now - kMaxCatchUp;
      now = sim_now + kMaxCatchUp;
    }
    while (sim_now < now) {
      sim_now = std::min<needlepick::Timestamp>(sim_now + kTick, now);
      (void)streamer.step(sim_now);  // errors are counted in the streamer and logged below
    }
    if (now >= next_log) {
      next_log += kLogPeriod;
      const auto& c = streamer.counters();
      if (c.datagrams_received != logged_received || c.datagrams_rejected > 0) {
        logged_received = c.datagrams_received;
        std::cerr << "firmware_sim: received " << c.datagrams_received << ", applied "
                  << c.commands_applied << ", refused " << c.commands_refused << ", rejected "
                  << c.datagrams_rejected << ", sent " << c.datagrams_sent;
        if (!streamer.last_rejection().empty()) {
          std::cerr << " (last rejection: " << streamer.last_rejection() << ")";
        }
        if (behind > needlepick::Duration::zero()) {
          std::cerr << "; simulated time is " << needlepick::to_seconds(behind)
                    << " s behind real time";
        }
        std::cerr << "\n";
      }
    }
    deadline += kTick;
    const auto late = std::chrono::steady_clock::now() - deadline;
    if (late > std::chrono::milliseconds(100)) deadline = std::chrono::steady_clock::now();
    std::this_thread::sleep_until(deadline);
  }
  (void)robot->deactivate();
  nlohmann::json out = summary(streamer.counters(), needlepick::to_seconds(clock.now()));
  out["sim_time_s"] = needlepick::to_seconds(sim_now);
  std::cout << out.dump() << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string_view> args(argv + 1, argv + argc);
  Options options;
  try {
    options = parse_options(args);
  } catch (const UsageError& e) {
    std::cerr << kUsage;
    return print_error("invalid_argument", e.what(), 2);
  }
  if (options.help) {
    std::cout << kUsage;
    return 0;
  }
  try {
    return run(options);
  } catch (const std::exception& e) {
    // Configuration errors (bad --config file or field) surface here, named by the config layer.
    return print_error("config", e.what(), 1);
  }
}
