// firmware_sim: the simulated dVRK system application with sawSocketStreamer components, as
// upstream's (docs/dvrk.md).
//
//   firmware_sim --streamer-config FILE [--system-streamer-config FILE] [--config FILE] [--seed S]
//                [--period S] [--drop P] [--duplicate P] [--reorder P]
//                [--command-drop P] [--command-duplicate P] [--command-reorder P]
//   firmware_sim accuracy [--config FILE] [--poses N] [--seed S]
//
// Runs a 1 kHz loop on the steady clock until SIGTERM/SIGINT, then prints one JSON line with
// the datagram counts on stdout and exits 0. Logs go to stderr. `accuracy` instead drives the
// simulated arm over the task workspace and prints its tip accuracy as one JSON object
// (firmware_sim/arm_accuracy.h).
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

#include "app/data_paths.h"
#include "core/config.h"
#include "firmware_sim/arm/arm_accuracy.h"
#include "firmware_sim/arm/arm_config.h"
#include "firmware_sim/backend/sim_robot_io.h"
#include "firmware_sim/streamer/udp_streamer.h"
#include "firmware_sim/world/scene_config.h"
#include "robot_io/robot_io_config.h"

namespace {

using needlepick::Status;

constexpr std::string_view kUsage =
    "usage: firmware_sim --streamer-config FILE [--system-streamer-config FILE]\n"
    "                    [--config FILE] [--seed S] [--period S]\n"
    "                    [--drop P] [--duplicate P] [--reorder P]\n"
    "                    [--command-drop P] [--command-duplicate P] [--command-reorder P]\n"
    "\n"
    "The simulated dVRK PSM1 behind sawSocketStreamer components that behave as upstream's: the\n"
    "arm streamer sends each of its configured read commands every period, one JSON datagram\n"
    "each, to the \"ip\"/\"port\" of FILE (the client binds that port) from an unbound socket,\n"
    "forwards its write events (operating_state) when they fire, and executes the configured void\n"
    "and write commands that arrive on that socket; state_command strings are ignored with a\n"
    "warning, as a real arm does. The optional system streamer serves power_on, home and\n"
    "power_off. Runs until SIGTERM or SIGINT, then prints one JSON line of counts on stdout.\n"
    "\n"
    "  --streamer-config FILE         the arm streamer's configuration, upstream's format\n"
    "                                 (e.g. config/dvrk/streamer-PSM1.json)\n"
    "  --system-streamer-config FILE  the system streamer's (config/dvrk/streamer-system.json)\n"
    "  --config FILE     firmware_sim configuration (default: config/firmware_sim.json of the\n"
    "                    data directory, ../share/needlepick beside this executable or\n"
    "                    $NEEDLEPICK_DATA_DIR)\n"
    "  --seed S          seed of the simulation and of the fault injection (default 1)\n"
    "  --period S        the streamers' period in seconds (default 0.01, as upstream's example)\n"
    "  --drop P          probability of dropping each sent datagram (default 0)\n"
    "  --duplicate P     probability of sending a datagram twice (default 0)\n"
    "  --reorder P       probability of delaying a datagram by one period, so that it arrives\n"
    "                    after newer ones (default 0)\n"
    "  --command-drop P, --command-duplicate P, --command-reorder P\n"
    "                    the same for each received command datagram: ignore it, apply it\n"
    "                    twice, or apply it after the next command (default 0)\n"
    "\n"
    "usage: firmware_sim accuracy [--config FILE] [--poses N] [--seed S]\n"
    "\n"
    "Drives the simulated arm of FILE through its PID over N tool poses covering the task\n"
    "workspace (the needle's waypoint box of the scene, grown by 1 cm), each approached from\n"
    "below and from above, registers the reported (nominal FK) tips to the true tips as X_RW\n"
    "registration would, and prints one JSON object: tip_error_mm after registration,\n"
    "before_registration_mm, bias_mm, hysteresis_loop_width_mm and the configuration used.\n"
    "\n"
    "  --config FILE     firmware_sim configuration (default: the shipped one)\n"
    "  --poses N         poses to visit, at least 3 (default 27)\n"
    "  --seed S          seed of the sensor noise; the arm's error comes from arm.error.arm_seed\n"
    "                    (default 1)\n";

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
  needlepick::sim_streamer::UdpStreamerConfig streamer;
  std::filesystem::path arm_file;
  std::filesystem::path system_file;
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

Options parse_options(const std::vector<std::string_view>& args) {
  Options o;
  bool have_arm = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string_view flag = args[i];
    if (flag == "--help" || flag == "-h") {
      o.help = true;
      return o;
    }
    if (i + 1 >= args.size())
      throw UsageError("unknown option or missing value: " + std::string(flag));
    const std::string_view value = args[++i];
    if (flag == "--streamer-config") {
      o.arm_file = std::filesystem::path(std::string(value));
      have_arm = true;
    } else if (flag == "--system-streamer-config") {
      o.system_file = std::filesystem::path(std::string(value));
    } else if (flag == "--period") {
      const double period_s = parse_number<double>(value, flag);
      if (!(period_s >= 1e-4 && period_s <= 1.0)) throw UsageError("--period must be 0.0001..1 s");
      o.streamer.period = needlepick::from_seconds(period_s);
    } else if (flag == "--config") {
      o.sim.config_file = std::filesystem::path(std::string(value));
    } else if (flag == "--seed") {
      o.sim.seed = parse_number<std::uint64_t>(value, flag);
      o.streamer.faults.seed = o.sim.seed;
    } else if (flag == "--drop") {
      o.streamer.faults.drop_probability = parse_probability(value, flag);
    } else if (flag == "--duplicate") {
      o.streamer.faults.duplicate_probability = parse_probability(value, flag);
    } else if (flag == "--reorder") {
      o.streamer.faults.reorder_probability = parse_probability(value, flag);
    } else if (flag == "--command-drop") {
      o.streamer.faults.command_drop_probability = parse_probability(value, flag);
    } else if (flag == "--command-duplicate") {
      o.streamer.faults.command_duplicate_probability = parse_probability(value, flag);
    } else if (flag == "--command-reorder") {
      o.streamer.faults.command_reorder_probability = parse_probability(value, flag);
    } else {
      throw UsageError("unknown option " + std::string(flag));
    }
  }
  if (!have_arm) throw UsageError("--streamer-config FILE is required");
  return o;
}

int print_error(std::string_view code, const std::string& message, int exit_code) {
  const nlohmann::json out = {{"error", {{"code", code}, {"message", message}}}};
  std::cout << out.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) << std::endl;
  std::cerr << "firmware_sim: " << message << "\n";
  return exit_code;
}

nlohmann::json summary(const needlepick::sim_streamer::UdpStreamerCounters& c, double uptime_s) {
  return {{"datagrams_received", c.datagrams_received},
          {"commands_applied", c.commands_applied},
          {"commands_refused", c.commands_refused},
          {"datagrams_rejected", c.datagrams_rejected},
          {"state_commands_ignored", c.state_commands_ignored},
          {"system_commands", c.system_commands},
          {"servo_jp_executed", c.servo_jp_executed},
          {"periods", c.periods},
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
  // The shipped configuration: the default --config and the files a config leaves out.
  const std::filesystem::path& config_dir = needlepick::app::data_paths().config;
  needlepick::SimRobotIoConfig sim = o.sim;
  if (sim.config_file.empty()) {
    sim.config_file = needlepick::default_firmware_sim_config_path(config_dir);
  }
  std::unique_ptr<needlepick::sim_backend::SimRobotIo> robot =
      needlepick::sim_backend::make_sim_robot_io(sim, config_dir);
  if (Status s = robot->configure(); !s) {
    return print_error(needlepick::status_slug(s.code()), "configure: " + s.message(), 1);
  }
  if (Status s = robot->activate(); !s) {
    return print_error(needlepick::status_slug(s.code()), "activate: " + s.message(), 1);
  }
  needlepick::sim_streamer::UdpStreamerConfig streamer_cfg = o.streamer;
  streamer_cfg.arm = needlepick::sim_streamer::load_streamer_config(o.arm_file);
  if (!o.system_file.empty()) {
    streamer_cfg.system = needlepick::sim_streamer::load_streamer_config(o.system_file);
  }
  std::unique_ptr<needlepick::sim_streamer::UdpStreamer> streamer_owner;
  try {
    streamer_owner = std::make_unique<needlepick::sim_streamer::UdpStreamer>(*robot, streamer_cfg);
  } catch (const std::invalid_argument& e) {
    return print_error("config", o.arm_file.string() + ": " + e.what(), 1);
  }
  needlepick::sim_streamer::UdpStreamer& streamer = *streamer_owner;
  if (Status s = streamer.open(); !s) {
    return print_error(needlepick::status_slug(s.code()), s.message(), 1);
  }
  std::cerr << "firmware_sim: arm streamer sends to udp " << streamer_cfg.arm.ip << ":"
            << streamer_cfg.arm.port << " every " << needlepick::to_seconds(streamer_cfg.period)
            << " s";
  if (streamer_cfg.system) {
    std::cerr << "; system streamer to " << streamer_cfg.system->ip << ":"
              << streamer_cfg.system->port;
  }
  std::cerr << " (seed " << sim.seed << ", config " << sim.config_file.string() << ")\n";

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
        if (!streamer.last_warning().empty()) {
          std::cerr << " (last warning: " << streamer.last_warning() << ")";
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

namespace {

struct AccuracyOptions {
  std::filesystem::path config_file;
  needlepick::sim_arm::ArmAccuracyOptions run;
  bool help = false;
};

AccuracyOptions parse_accuracy_options(const std::vector<std::string_view>& args) {
  AccuracyOptions o;
  for (std::size_t i = 1; i < args.size(); ++i) {
    const std::string_view flag = args[i];
    if (flag == "--help" || flag == "-h") {
      o.help = true;
      return o;
    }
    if (i + 1 >= args.size()) {
      throw UsageError("unknown option or missing value: " + std::string(flag));
    }
    const std::string_view value = args[++i];
    if (flag == "--config") {
      o.config_file = std::filesystem::path(std::string(value));
    } else if (flag == "--poses") {
      o.run.poses = parse_number<int>(value, flag);
      if (o.run.poses < 3 || o.run.poses > 10000) throw UsageError("--poses must be 3..10000");
    } else if (flag == "--seed") {
      o.run.seed = parse_number<std::uint64_t>(value, flag);
    } else {
      throw UsageError("unknown option " + std::string(flag));
    }
  }
  return o;
}

int run_accuracy(const AccuracyOptions& o) {
  namespace sim_arm = needlepick::sim_arm;
  namespace sim_world = needlepick::sim_world;
  const std::filesystem::path& config_dir = needlepick::app::data_paths().config;
  const std::filesystem::path file = o.config_file.empty()
                                         ? needlepick::default_firmware_sim_config_path(config_dir)
                                         : o.config_file;
  const sim_arm::FirmwareSimConfig config = sim_arm::load_firmware_sim_config(file, config_dir);
  const std::filesystem::path scene_file = config.scene_file.empty()
                                               ? sim_world::default_scene_config_path(config_dir)
                                               : config.scene_file;
  const sim_world::SceneConfig scene = sim_world::load_scene_config(scene_file);
  nlohmann::json out = sim_arm::measure_arm_accuracy(config, scene, o.run);
  out["config"]["file"] = file.string();
  out["config"]["scene_file"] = scene_file.string();
  std::cout << out.dump() << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string_view> args(argv + 1, argv + argc);
  if (!args.empty() && args[0] == "accuracy") {
    AccuracyOptions accuracy;
    try {
      accuracy = parse_accuracy_options(args);
    } catch (const UsageError& e) {
      std::cerr << kUsage;
      return print_error("invalid_argument", e.what(), 2);
    }
    if (accuracy.help) {
      std::cout << kUsage;
      return 0;
    }
    try {
      return run_accuracy(accuracy);
    } catch (const needlepick::app::DataDirError& e) {
      return print_error("data_dir", e.what(), 1);
    } catch (const needlepick::ConfigError& e) {
      return print_error("config", e.what(), 1);
    } catch (const std::exception& e) {
      // The arm faulted, too few poses were reachable, or the registration failed.
      return print_error("accuracy", e.what(), 1);
    }
  }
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
  } catch (const needlepick::app::DataDirError& e) {
    return print_error("data_dir", e.what(), 1);
  } catch (const std::exception& e) {
    // Configuration errors (bad --config file or field) surface here, named by the config layer.
    return print_error("config", e.what(), 1);
  }
}
