// Contact model of the PSM instrument's jaws and the needle: when the jaws close with
// the needle wire between them the needle becomes rigidly attached to the jaws; otherwise the
// closure is a miss with the distance by which the wire was missed. Opening the jaws releases it.
//
// Jaw frame T (the dVRK tool tip: frame K moved `jaw_tip_offset_m` along z_K, same orientation):
//   * origin at the tip of the closed jaws, on the jaws' centre line;
//   * z_T along the jaws, from the hinge towards the tip; the hinge (the wrist-yaw axis) is
//     `length_m` behind the tip, at z_T = -length_m;
//   * x_T along the hinge axis, i.e. across the width of the jaws;
//   * y_T the opening direction: the two fingers rotate about the hinge by +-opening/2 in the
//     y_T-z_T plane, so the closed jaws meet in the closing plane y_T = 0.
// With the dVRK's tooltip_offset, x_K is minus the wrist-yaw axis z_6 and y_K is -x_6, so this is
// exactly dVRK's measured_cp orientation.
//
// Capture rule: at the closure (the jaw angle falling below `closed_below_rad` after having been
// above `open_above_rad`) the wire is held when part of its centreline lies inside the wedge the
// fingers swept while closing from their widest opening: |x_T| <= width/2, -length <= z_T <= 0
// and |y_T| <= (z_T + length) * tan(opening/2) + wire radius. The closing fingers sweep such wire
// into the closing plane; wire whose centreline is outside the jaw width or beyond the tip slips
// out. The grasp point is the middle (in arc length) of the held stretch of wire.
#pragma once

#include <optional>

#include "core/frames.h"
#include "core/time.h"
#include "firmware_sim/needle.h"

namespace needlepick::firmware_sim {

struct JawConfig {
  /// Length of the fingers, hinge to tip (Large Needle Driver: about 10 mm). Unit: m.
  /// Default 0.010.
  double length_m = 0.010;
  /// Width of the fingers across x_T. Unit: m. Default 0.0025.
  double width_m = 0.0025;
  /// The jaws count as closed below this jaw angle. Unit: rad. Default 0.05.
  double closed_below_rad = 0.05;
  /// The jaws count as open above this jaw angle (hysteresis above `closed_below_rad`).
  /// Unit: rad. Default 0.15.
  double open_above_rad = 0.15;
};

/// Throws std::invalid_argument for non-positive sizes or thresholds out of order.
void validate(const JawConfig& config);

/// What a closure of the jaws did.
struct GraspReport {
  Timestamp stamp{0};
  /// True when the wire was between the jaws and is now held.
  bool grasped = false;
  /// Widest jaw opening of the closing stroke. Unit: rad.
  double opening_rad = 0.0;
  /// Jaw and needle poses at the closure, in W, and the needle in the jaw frame.
  Pose X_WT = Pose::Identity();
  Pose X_WN = Pose::Identity();
  Pose X_TN = Pose::Identity();

  // Valid when grasped:
  /// Arc length from the needle tip of the grasp point, and as a fraction of the arc. Unit: m.
  double arc_length_m = 0.0;
  double arc_fraction = 0.0;
  /// Length of wire held between the jaws. Unit: m.
  double held_length_m = 0.0;
  /// Grasp point (on the wire centreline) in T.
  Vector3 p_T_grasp = Vector3::Zero();
  /// Distance from the jaws' centre line (x_T = y_T = 0, -length <= z_T <= 0) to the wire
  /// centreline at the grasp point. Unit: m.
  double centre_line_distance_m = 0.0;
  /// Needle-plane normal z_N expressed in T (unit vector).
  Vector3 n_T_needle = Vector3::UnitZ();
  /// Angle between the needle-plane normal z_N and the jaw axis z_T, in [0, pi]: 0 when the
  /// needle plane is perpendicular to the jaws with the needle turning counter-clockwise about
  /// z_T from tip to tail. Unit: rad.
  double normal_to_jaw_axis_rad = 0.0;
  /// Angle between the wire tangent at the grasp point and the jaw axis, in [0, pi/2]; pi/2 when
  /// the wire crosses the jaws square. Unit: rad.
  double tangent_to_jaw_axis_rad = 0.0;

  // Always valid:
  /// Gap between the closed jaws (the rectangle |x_T| <= width/2, y_T = 0, -length <= z_T <= 0)
  /// and the wire surface; 0 when they touch. Unit: m.
  double miss_distance_m = 0.0;
  /// Arc length of the wire point nearest to the closed jaws. Unit: m.
  double nearest_arc_length_m = 0.0;
  /// Distance from the jaw tip (T's origin) to the wire surface, 0 when inside it. Unit: m.
  double tip_distance_m = 0.0;
};

/// The capture rule and the measurements of a closure, as a pure function of the needle pose
/// in the jaw frame and the widest opening of the closing stroke. Fills everything except
/// `stamp`, `X_WT` and `X_WN`.
GraspReport evaluate_jaw_closure(const Needle& needle, const JawConfig& jaw, const Pose& X_TN,
                                 double opening_rad);

enum class GraspEventType { kGrasped, kMissed, kReleased };

struct GraspEvent {
  GraspEventType type = GraspEventType::kMissed;
  /// For kGrasped/kMissed the closure's report; for kReleased the report of the grasp that
  /// ended, with `stamp` set to the release time.
  GraspReport report;
};

/// Jaw state machine and the attachment of the needle to the jaws. Step it every tick with the
/// true jaw pose and angle.
class GraspModel {
 public:
  /// Throws std::invalid_argument for an invalid jaw config.
  GraspModel(Needle needle, JawConfig jaw);

  /// Feeds the jaw pose X_WT, the jaw angle and the needle's pose X_WN at `now`; returns the
  /// event of this tick, if any. A non-finite angle or pose is ignored.
  std::optional<GraspEvent> update(Timestamp now, const Pose& X_WT, double jaw_angle_rad,
                                   const Pose& X_WN);

  bool jaws_open() const { return jaws_open_; }
  bool holds_needle() const { return holds_needle_; }
  /// The needle in the jaw frame, frozen at the grasp; meaningful while holds_needle().
  const Pose& X_TN() const { return X_TN_; }
  /// The report of the last closure (grasp or miss), if any.
  const std::optional<GraspReport>& last_closure() const { return last_closure_; }
  const JawConfig& jaw() const { return jaw_; }
  const Needle& needle() const { return needle_; }

 private:
  Needle needle_;
  JawConfig jaw_;
  bool initialised_ = false;
  bool jaws_open_ = false;
  double opening_rad_ = 0.0;
  bool holds_needle_ = false;
  Pose X_TN_ = Pose::Identity();
  std::optional<GraspReport> last_closure_;
};

}  // namespace needlepick::firmware_sim
