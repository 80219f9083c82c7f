// The accuracy check of the simulated arm (`firmware_sim accuracy`): drives the arm through its
// PID over a grid of tool poses covering the task workspace, approaching each from both sides
// so that the backlash shows, and compares what the robot reports (nominal FK of the encoders)
// with where the tip truly is, before and after a rigid registration (the X_RW a user would
// fit with this arm).
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>

#include "firmware_sim/arm/arm_config.h"
#include "firmware_sim/world/scene_config.h"

namespace needlepick::sim_arm {

struct ArmAccuracyOptions {
  /// Tool poses to visit (each approached from below and from above). Default 27.
  int poses = 27;
  /// Seed of the arm's sensor noise (a trial's); the systematic error comes from the config's
  /// arm_seed. Default 1.
  std::uint64_t seed = 1;
};

/// Runs the check on the arm of `config` in the workspace of `scene` (its X_RW and the needle's
/// waypoint box) and returns one JSON object: tip_error_mm {mean, median, p95, max} after
/// registration, before_registration_mm {...}, bias_mm {x, y, z} and rms_per_axis_mm after
/// registration (frame R), hysteresis_loop_width_mm {mean, median, p95, max}, the registration
/// and the configuration used. Throws std::runtime_error when the arm faults or fewer than
/// three poses are reachable, std::invalid_argument for poses < 3.
nlohmann::json measure_arm_accuracy(const FirmwareSimConfig& config,
                                    const sim_world::SceneConfig& scene,
                                    const ArmAccuracyOptions& options);

/// The error-model section of the arm config as JSON (the file's "arm.error" layout).
nlohmann::json arm_error_to_json(const ArmErrorConfig& error);

}  // namespace needlepick::sim_arm
