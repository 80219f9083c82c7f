// Brings a RobotIo backend up to ENABLED and homed, as `needlepick run` does before anything
// moves: configure, activate, enable, home, with a deadline, on the steady clock.
#pragma once

#include <chrono>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "robot_io/robot_io.h"

namespace needlepick::app {

struct BringupReport {
  Status status;
  /// Seconds from activate() to ENABLED and to homed (negative when not reached).
  double enabled_after_s = -1.0;
  double homed_after_s = -1.0;
  nlohmann::json state;  // operating_state and measured_js at the end
};

/// Runs the cyclic read/write loop at 1 kHz until the arm is ENABLED and homed or `timeout`
/// passes; then holds and deactivates. Never throws.
BringupReport bring_up(RobotIo& robot, std::chrono::milliseconds timeout);

}  // namespace needlepick::app
