#include "vision/marker_tracker_config.h"

#include "core/field_check.h"

namespace needlepick {

void validate(const MarkerTrackerConfig& config) {
  const FieldCheck require("marker tracker");
  require(config.initialisation == "automatic" || config.initialisation == "manual",
          "initialisation", "must be automatic or manual");
  require(config.window_margin_px >= 0.0, "window_margin_px", "must be >= 0");
  require(config.window_sigma_scale >= 0.0, "window_sigma_scale", "must be >= 0");
  require(config.max_window_half_px >= 4.0, "max_window_half_px", "must be >= 4");
  require(config.max_coast_frames >= 0, "max_coast_frames", "must be >= 0");
  require(config.acceleration_noise_px_s2 > 0.0, "acceleration_noise_px_s2", "must be > 0");
  require(config.measurement_noise_px > 0.0, "measurement_noise_px", "must be > 0");
  require(config.initial_velocity_std_px_s > 0.0, "initial_velocity_std_px_s", "must be > 0");
  require(config.gate_px > 0.0, "gate_px", "must be > 0");
  require(config.epipolar_tolerance_px > 0.0, "epipolar_tolerance_px", "must be > 0");
  require(config.distance_tolerance_m > 0.0, "distance_tolerance_m", "must be > 0");
  require(config.identity_memory_s >= 0.0, "identity_memory_s", "must be >= 0");
  require(config.identity_memory_gate_m > 0.0, "identity_memory_gate_m", "must be > 0");
  require(config.reacquire_half_px >= 4.0, "reacquire_half_px", "must be >= 4");
  require(config.full_search_every_frames >= 1, "full_search_every_frames", "must be >= 1");
  require(config.truncation_length_ratio >= 0.0 && config.truncation_length_ratio <= 1.0,
          "truncation_length_ratio", "must be in [0, 1]");
  require(config.nominal_frame_period_s > 0.0, "nominal_frame_period_s", "must be > 0");
}

}  // namespace needlepick
