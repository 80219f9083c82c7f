// The tool loop (endpoint closed loop): δ_R, the filtered difference between where the tool band
// is seen and where the arm's kinematics put it. Two frames share the robot base: R, the truth
// (the camera sees it, through the calibration X_RE), and Rk, the base as the kinematics believe
// it (FK of the measured joints). δ_R = p_R_band − p_Rk_band, so a kinematic position plus δ is
// the true one, and commanding p − δ puts the true tip at p.
#pragma once

#include <cstdint>

#include "control/task_config.h"
#include "core/frames.h"
#include "core/joints.h"
#include "core/time.h"
#include "kinematics/psm_model.h"
#include "vision/perception.h"
#include "vision/tool_marker_observer.h"

namespace needlepick::control {

/// Filters tool-band sightings into the correction δ_R (a step object: one update per frame).
class ToolCorrection {
 public:
  /// `X_RE`: the left camera in the robot base. Keeps a reference to `model`.
  ToolCorrection(const PsmModel& model, const ToolLoopConfig& config, const Pose& X_RE);

  /// One frame at `now`: `tool` is the band seen in the frame of `perception` (nullptr: not
  /// looked for), `q_at_capture` the measured joints when that frame was captured. A correction
  /// older than `max_age_s` lapses first. Returns whether the sighting was used.
  bool update(Timestamp now, const ToolMarkerObservation* tool, const PerceptionOutput* perception,
              const JointPositions& q_at_capture);

  /// δ_R when the loop is on and has a current correction, else zero. Unit: m.
  Vector3 delta_R() const { return valid() ? delta_R_ : Vector3::Zero(); }
  bool valid() const { return config_.enabled && valid_; }
  /// Sightings used so far.
  std::uint64_t observations() const { return observations_; }

  /// The band's centre for joints q as the kinematics put it (Rk): halfway between the wrist
  /// and the jaw hinge.
  Vector3 tool_band_Rk(const JointPositions& q) const;
  /// Where the band should be seen (E) for joints q: kinematic position plus δ.
  Vector3 predicted_tool_band_E(const JointPositions& q) const;

 private:
  const PsmModel& model_;
  ToolLoopConfig config_;
  Pose X_ER_;
  Pose X_RE_;
  Vector3 delta_R_ = Vector3::Zero();
  Timestamp stamp_{0};
  bool valid_ = false;
  std::uint64_t observations_ = 0;
};

}  // namespace needlepick::control
