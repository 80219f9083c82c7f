// Lock-step benchmark of the `sim` backend: 60 s of simulated time at 1 kHz — read,
// servo_jp + jaw/servo_jp of a smooth standard trajectory, write — on a simulated clock. Prints
// one JSON object: wall time, speed-up over real time, and the servo tracking error per axis.
//
// The standard trajectory: after enable + home, every axis follows
//   q_i(t) = home_i + A_i·(1 − cos 2π f_i t)
// with A = [0.3, 0.2, 0.03, 0.5, 0.4, 0.4, 0.3] (rad, m for the insertion, the jaw last) and
// f = [0.2, 0.25, 0.2, 0.3, 0.3, 0.35, 0.25] Hz: peak speeds 0.38, 0.31 rad/s, 0.038 m/s,
// 0.94, 0.75, 0.88, 0.47 rad/s, well inside the dVRK limits. The tracking error is measured_js at
// each read against the trajectory at the same instant (so it includes the one-cycle command
// latency), over the trajectory part of the run only.
//
// Usage: lockstep_bench [--seconds S] [--seed N]
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <string>

#include "firmware_sim/backend/sim_robot_io.h"
#include "support/shipped_config.h"

using namespace needlepick;

namespace {

constexpr int kAxes = kPsmJointCount + 1;
constexpr std::array<double, kAxes> kAmplitude{0.3, 0.2, 0.03, 0.5, 0.4, 0.4, 0.3};
constexpr std::array<double, kAxes> kFrequency_hz{0.2, 0.25, 0.2, 0.3, 0.3, 0.35, 0.25};

double goal_of(int axis, double home, double t) {
  const auto u = static_cast<std::size_t>(axis);
  return home + kAmplitude[u] * (1.0 - std::cos(2.0 * std::numbers::pi * kFrequency_hz[u] * t));
}

[[noreturn]] void fail(const std::string& code, const std::string& message) {
  std::cout << nlohmann::json{{"error", {{"code", code}, {"message", message}}}}.dump() << "\n";
  std::exit(1);
}

}  // namespace

int main(int argc, char** argv) {
  double seconds = 60.0;
  std::uint64_t seed = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help") {
      std::cout << "usage: lockstep_bench [--seconds S] [--seed N]\n";
      return 0;
    }
    if (i + 1 >= argc) fail("invalid_argument", "missing value for " + arg);
    if (arg == "--seconds") {
      seconds = std::strtod(argv[++i], nullptr);
    } else if (arg == "--seed") {
      seed = std::strtoull(argv[++i], nullptr, 10);
    } else {
      fail("invalid_argument", "unknown option " + arg);
    }
  }
  if (!(seconds > 0.0 && seconds <= 3600.0)) fail("invalid_argument", "--seconds out of range");

  std::unique_ptr<sim_backend::SimRobotIo> io;
  try {
    SimRobotIoConfig cfg;
    cfg.seed = seed;
    io = sim_backend::make_sim_robot_io(cfg, shipped_config_dir());
  } catch (const std::exception& e) {
    fail("config", e.what());
  }
  if (!io->configure() || !io->activate()) fail("internal", "cannot activate the sim backend");

  const Duration period = std::chrono::milliseconds(1);
  const auto total_cycles = static_cast<std::int64_t>(std::llround(seconds * 1e3));
  Timestamp now{0};
  bool homing_requested = false;
  bool tracking = false;
  double t_traj = 0.0;
  std::array<double, kAxes> home{};
  std::array<double, kAxes> max_error{};
  std::array<double, kAxes> sum_sq_error{};
  std::int64_t tracked_cycles = 0;
  double homed_at_s = -1.0;

  const auto wall_start = std::chrono::steady_clock::now();
  if (!io->state_command(StateCommand::kEnable)) fail("internal", "enable refused");
  for (std::int64_t cycle = 0; cycle < total_cycles; ++cycle) {
    now += period;
    if (!io->read(now)) fail("internal", "read failed");
    const RobotState& s = io->state();
    if (s.operating_state.state == OperatingState::kFault) {
      fail("fault", "the arm faulted: " + s.operating_state.sub_state);
    }
    if (!tracking) {
      if (s.operating_state.state == OperatingState::kEnabled && !homing_requested) {
        if (Status h = io->state_command(StateCommand::kHome); !h) fail("home", h.message());
        homing_requested = true;
      } else if (homing_requested && s.operating_state.is_homed && !s.operating_state.is_busy) {
        tracking = true;
        homed_at_s = to_seconds(now);
        for (int i = 0; i < kPsmJointCount; ++i)
          home[static_cast<std::size_t>(i)] = s.setpoint_js.position[i];
        home[kPsmJointCount] = s.jaw_setpoint_js.position_rad;
      }
    }
    if (tracking) {
      for (int i = 0; i < kAxes; ++i) {
        const auto u = static_cast<std::size_t>(i);
        const double measured =
            i < kPsmJointCount ? s.measured_js.position[i] : s.jaw_measured_js.position_rad;
        const double e = measured - goal_of(i, home[u], t_traj);
        max_error[u] = std::max(max_error[u], std::abs(e));
        sum_sq_error[u] += e * e;
      }
      ++tracked_cycles;
      t_traj += to_seconds(period);
      JointPositions q;
      for (int i = 0; i < kPsmJointCount; ++i) {
        q[i] = goal_of(i, home[static_cast<std::size_t>(i)], t_traj);
      }
      if (!io->servo_jp(q)) fail("internal", "servo_jp refused");
      if (!io->jaw_servo_jp(goal_of(kPsmJointCount, home[kPsmJointCount], t_traj))) {
        fail("internal", "jaw/servo_jp refused");
      }
    }
    if (!io->write(now)) fail("internal", "write failed");
  }
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  if (tracked_cycles == 0) fail("internal", "the arm never homed");

  nlohmann::json max_json = nlohmann::json::array();
  nlohmann::json rms_json = nlohmann::json::array();
  for (int i = 0; i < kAxes; ++i) {
    const auto u = static_cast<std::size_t>(i);
    max_json.push_back(max_error[u]);
    rms_json.push_back(std::sqrt(sum_sq_error[u] / static_cast<double>(tracked_cycles)));
  }
  const sim_arm::JudgeReport judge = io->judge().report();
  const nlohmann::json out = {
      {"benchmark", "sim_lockstep"},
      {"simulated_s", seconds},
      {"rate_hz", 1000},
      {"pid_rate_hz", io->arm().config().pid_rate_hz},
      {"cycles", total_cycles},
      {"pid_ticks", io->arm().tick_count()},
      {"wall_time_s", wall_s},
      {"speedup", seconds / wall_s},
      {"wall_us_per_cycle", wall_s * 1e6 / static_cast<double>(total_cycles)},
      {"homed_at_s", homed_at_s},
      {"tracking_error",
       {{"axes", {"yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw", "jaw"}},
        {"units", "rad (m for insertion)"},
        {"max", max_json},
        {"rms", rms_json},
        {"tracked_s", static_cast<double>(tracked_cycles) * 1e-3}}},
      {"judge_events", judge.total()},
      {"final_state", std::string(operating_state_name(io->state().operating_state.state))}};
  std::cout << out.dump() << "\n";
  return 0;
}
