#include "app/robot_bringup.h"

#include <thread>

#include "core/time.h"

namespace needlepick::app {

BringupReport bring_up(RobotIo& robot, std::chrono::milliseconds timeout) {
  BringupReport report;
  if (Status st = robot.configure(); !st) {
    report.status = st;
    return report;
  }
  if (Status st = robot.activate(); !st) {
    report.status = st;
    return report;
  }
  const SteadyClock clock;
  const Timestamp start = clock.now();
  const Timestamp deadline = start + timeout;
  bool enable_sent = false;
  bool home_sent = false;
  std::chrono::steady_clock::time_point next_tick = std::chrono::steady_clock::now();
  while (true) {
    const Timestamp now = clock.now();
    (void)robot.read(now);
    const RobotState& s = robot.state();
    const bool enabled = !s.stale && s.operating_state.state == OperatingState::kEnabled;
    if (enabled && report.enabled_after_s < 0.0) report.enabled_after_s = to_seconds(now - start);
    if (enabled && s.operating_state.is_homed && !s.operating_state.is_busy) {
      report.homed_after_s = to_seconds(now - start);
      break;
    }
    if (!s.stale && s.operating_state.state == OperatingState::kFault && enable_sent) {
      report.status = {StatusCode::kFault,
                       "arm faulted during bring-up: " + s.operating_state.sub_state};
      break;
    }
    if (now > deadline) {
      report.status = {
          s.stale ? StatusCode::kUnavailable : StatusCode::kTimeout,
          s.stale ? "no state from the robot (backend " + std::string(robot.backend()) + ")"
                  : "arm not enabled and homed in time (state " +
                        std::string(operating_state_name(s.operating_state.state)) + ")"};
      break;
    }
    if (!s.stale && !enable_sent) {
      enable_sent = robot.state_command(StateCommand::kEnable).is_ok();
    } else if (enabled && !home_sent && !s.operating_state.is_homed) {
      home_sent = robot.state_command(StateCommand::kHome).is_ok();
    }
    (void)robot.write(now);
    next_tick += std::chrono::milliseconds(1);
    std::this_thread::sleep_until(next_tick);
  }
  const RobotState& s = robot.state();
  report.state = {{"operating_state",
                   {{"state", operating_state_name(s.operating_state.state)},
                    {"is_homed", s.operating_state.is_homed},
                    {"is_busy", s.operating_state.is_busy},
                    {"sub_state", s.operating_state.sub_state}}},
                  {"measured_js", {{"position", s.measured_js.position.to_array()}}},
                  {"jaw", {{"position", s.jaw_measured_js.position_rad}}},
                  {"stale", s.stale}};
  (void)robot.hold();
  (void)robot.write(clock.now());
  (void)robot.deactivate();
  return report;
}

}  // namespace needlepick::app
