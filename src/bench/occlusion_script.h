// The tracking benchmark's occlusion script (tracking_bench.h): where the PSM instrument is at
// each instant.
//
// Most of the time the instrument is parked beside the needle (40 mm to one side of it, 15 mm
// up, as a second tool waits in the field). Every 2–3 s it sweeps in from that side towards one
// of the markers (chosen at random), between the camera and the needle (15–30 mm in front of
// it), dwells over that marker for 0.3–1.0 s while drifting a few millimetres across it, and
// retreats the way it came. Coming from the side, it passes over the nearer markers on the way,
// so one or two markers are hidden at a time. The geometry follows the needle's current ground
// truth, so the episodes hit the markers wherever the assistant moves the needle. The
// instrument's joints come from the analytic PSM arm solution for the wrist point, so the shaft
// really runs through the RCM.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <vector>

#include "core/frames.h"
#include "kinematics/psm_model.h"
#include "vision/needle_model.h"

namespace needlepick::bench {

constexpr double kMove_s = 0.25;          // sweep in / retreat, each
constexpr double kParkLateral_m = 0.040;  // beside the needle
constexpr double kParkUp_m = 0.015;
constexpr double kParkDepth_m = 0.020;  // in front of the needle, towards the camera
constexpr double kDriftHalf_m = 0.0015;
// The tool's axis crosses the marker's line of sight this far before the end of the shaft, so
// that the 8 mm shaft itself (not the thinner wrist) covers the marker.
constexpr double kShaftBeyond_m = 0.006;

struct OcclusionEpisode {
  double t_start_s = 0.0;
  double dwell_s = 0.0;
  std::size_t target = 0;
  double depth_m = 0.0;
  double end_s() const { return t_start_s + 2.0 * kMove_s + dwell_s; }
};

/// The seeded schedule of episodes over a sequence, and the instrument's wrist point at any time.
class OcclusionScript {
 public:
  /// Episodes every 2–3 s from about 1 s up to `duration_s` (none when not `enabled`); the
  /// approach side is drawn from `seed` either way. Unit: s.
  OcclusionScript(bool enabled, std::uint64_t seed, double duration_s);

  /// +1 or -1: the lateral side the instrument parks on and approaches from.
  double side() const { return side_; }
  const std::vector<OcclusionEpisode>& episodes() const { return episodes_; }
  /// How many episodes start at or before `t_s`. Unit: s.
  std::size_t episodes_started_before(double t_s) const {
    return static_cast<std::size_t>(
        std::count_if(episodes_.begin(), episodes_.end(),
                      [&](const OcclusionEpisode& e) { return e.t_start_s <= t_s; }));
  }

  /// The wrist point (end of the shaft) at time t, in E. `p_E_markers`: the true markers;
  /// `up_E`: the workspace's up direction in E; `p_E_rcm`: where the shaft enters.
  Vector3 wrist_E(double t_s, const std::array<Vector3, kMarkerCount>& p_E_markers,
                  const Vector3& up_E, const Vector3& p_E_rcm) const;

  /// The episodes starting before `t_s`: start, dwell, target marker, depth in front.
  nlohmann::json schedule_json(double t_s) const;

 private:
  double side_ = 1.0;
  std::vector<OcclusionEpisode> episodes_;
};

/// Joint positions that put the wrist point at p_R_wrist (branch "B", the one the real arm
/// uses), wrist straight. Returns false when that needs a joint out of its limits (then q is
/// clamped into them).
bool instrument_joints(const PsmModel& model, const Vector3& p_R_wrist, JointPositions& q);

}  // namespace needlepick::bench
