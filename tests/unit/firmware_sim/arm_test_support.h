// Shared helpers of the firmware_sim arm tests: the shipped config, the nominal model, and a
// "PC" that steps the arm in 1 ms increments and writes every step, as a 1 kHz controller does.
#pragma once

#include <chrono>
#include <filesystem>

#include "firmware_sim/arm/arm_config.h"
#include "firmware_sim/arm/psm_arm.h"
#include "kinematics/psm_model.h"
#include "support/shipped_config.h"

namespace needlepick::sim_arm::test {

inline constexpr Duration kMs = std::chrono::milliseconds(1);

inline std::filesystem::path shipped_config_path() {
  return std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "firmware_sim.json";
}

inline const FirmwareSimConfig& shipped() {
  static const FirmwareSimConfig config =
      load_firmware_sim_config(shipped_config_path(), shipped_config_dir());
  return config;
}

inline const PsmModel& nominal_model() {
  static const PsmModel model(
      load_psm_kinematics(default_psm_kinematics_path(shipped_config_dir())));
  return model;
}

inline SimulatedPsm make_arm(std::uint64_t seed = 1, const ArmConfig& arm = shipped().arm,
                             const JudgeConfig& judge = shipped().judge) {
  return SimulatedPsm(arm, judge, nominal_model(), seed);
}

/// Runs the arm for `seconds` in 1 ms steps; the PC keeps the watchdog fed unless told not to.
inline void run(SimulatedPsm& arm, double seconds, bool keep_alive = true) {
  const Timestamp end = arm.now() + from_seconds(seconds);
  while (arm.now() < end) {
    arm.step_to(arm.now() + kMs);
    if (keep_alive) arm.keep_alive();
  }
}

/// Runs until `done(arm)` or `timeout_s`; returns the simulated time it took (s).
template <typename Predicate>
double run_until(SimulatedPsm& arm, Predicate done, double timeout_s) {
  const Timestamp start = arm.now();
  const Timestamp end = start + from_seconds(timeout_s);
  while (!done(arm) && arm.now() < end) {
    arm.step_to(arm.now() + kMs);
    arm.keep_alive();
  }
  return to_seconds(arm.now() - start);
}

/// Measured positions of all seven axes.
inline AxisVector measured_axes(const SimulatedPsm& arm) {
  AxisVector v;
  v.head<kPsmJointCount>() = arm.measured_js().position.vector();
  v[kJawAxis] = arm.jaw_measured_js().position_rad;
  return v;
}

inline AxisVector setpoint_axes(const SimulatedPsm& arm) {
  AxisVector v;
  v.head<kPsmJointCount>() = arm.setpoint_js().position.vector();
  v[kJawAxis] = arm.jaw_setpoint_js().position_rad;
  return v;
}

inline JointPositions joints_of(const AxisVector& v) {
  return JointPositions(Vector6(v.head<kPsmJointCount>()));
}

}  // namespace needlepick::sim_arm::test
