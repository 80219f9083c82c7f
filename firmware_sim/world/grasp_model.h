// Contact model of the PSM instrument's jaws and the needle: the fingers close on the round wire,
// push, drag and rotate the needle (held compliantly by the assistant's grasper) until the wire is
// seated in the closing plane, or squeeze it out towards the tip; fingers that sweep into the wire
// while the jaws are open push the needle too. Opening the jaws releases it.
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
// Fingers: each is a slab of the jaw width, `length_m` long from the hinge and
// `finger_thickness_m` thick, whose inner (gripping) face is the plane through the hinge axis at
// +-half the jaw angle from the closing plane.
//
// Closure (the jaw angle falling below `closed_below_rad` after having been above
// `open_above_rad`), contact model (`contact_model`, the default):
//   1. The wire point to be gripped is the middle of the longest stretch of centreline inside the
//      wedge between the inner faces at the widest opening of the stroke (|x_T| <= width/2,
//      -length <= z_T <= 0); a centreline outside the faces is pushed away, not in: a miss.
//   2. In the hinge plane (y_T, z_T) the wire is a disc of the wire radius. One finger touching it
//      pushes it against the spring of the assistant's grasp; the wire sticks to the finger while
//      the spring's force lies inside the friction cone (|tangential| <= mu * normal) and slides
//      along the finger otherwise. Once both fingers touch it, the jaws' grip (newtons) dwarfs the
//      spring (millinewtons) and the wedge law alone decides: while the half-angle between the
//      faces exceeds atan(mu) the wire is squeezed out along the closing plane towards the tip,
//      otherwise it is trapped. A wire squeezed past the fingers' ends slips out: a miss.
//   3. Seating: the needle moves rigidly, about the assistant's compliant grasp (the least spring
//      energy), so that the trapped wire point lies in the closing plane at the trapped distance
//      from the hinge and the wire's tangent there lies in the closing plane (clamped flat). The
//      fingers stop where they touch the seated wire. A seat outside the jaw width, or one that
//      needs a pull on the assistant's grasp beyond its slip force, is a miss.
// The report's arc position and plane angle are those of the seated needle. Without an anchor (a
// needle nobody holds) the needle moves freely: the least motion that seats it.
// The ideal model (`contact_model` false, the earlier behaviour) holds the wire anywhere in the
// swept wedge, rigidly where it was.
#pragma once

#include <optional>

#include "core/frames.h"
#include "core/time.h"
#include "firmware_sim/world/needle.h"

namespace needlepick::sim_world {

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
  /// Thickness of each finger behind its gripping face, for the finger-wire collision of the
  /// approach. Unit: m. Default 0.0015 (the closed jaws of an 8 mm Large Needle Driver are about
  /// 3 mm high at the hinge).
  double finger_thickness_m = 0.0015;
  /// Contact model (the default) or the ideal capture (false: the wire anywhere in the swept
  /// wedge is held rigidly where it was; no approach collisions). Default true.
  bool contact_model = true;
  /// Static friction coefficient between the steel needle and the jaws' carbide inserts. No
  /// single published value exists: tabulated static coefficients of steel on hard metal run from
  /// 0.15 (technical, lubricated surfaces; Gieck, Engineering Formulas, 7th ed.) to 0.30 (the top
  /// of that range, about the 0.27 of oxide-covered steel in Blau, ASM Handbook vol. 18, 1992,
  /// appendix); the wet surgical field is lubricated, so the middle of 0.15-0.30 is taken.
  /// Default 0.225.
  double friction_coefficient = 0.225;
};

/// The assistant's grasp on the needle as the contact model sees it: a spring about the grasp
/// point (translation and rotation) with the loads at which the grasp slips.
struct NeedleAnchor {
  /// The grasp point on the needle, in N. Unit: m.
  Vector3 p_N = Vector3::Zero();
  /// Translational stiffness of the grasp point. Unit: N/m.
  double translational_stiffness_n_per_m = 500.0;
  /// Rotational stiffness about the grasp point. Unit: N*m/rad.
  double rotational_stiffness_nm_per_rad = 0.03;
  /// Force at which the needle is pulled through the grasper's jaws. Unit: N.
  double slip_force_n = 3.06;
  /// Torque at which the needle pivots in the grasper's jaws. Unit: N*m.
  double slip_torque_nm = 0.00153;
};

/// Throws std::invalid_argument naming the field for non-positive stiffnesses or slip loads.
void validate(const NeedleAnchor& anchor);

/// Throws std::invalid_argument for non-positive sizes or thresholds out of order.
void validate(const JawConfig& config);

/// What a closure of the jaws did.
struct GraspReport {
  Timestamp stamp{0};
  /// True when the wire was between the jaws and is now held.
  bool grasped = false;
  /// Widest jaw opening of the closing stroke. Unit: rad.
  double opening_rad = 0.0;
  /// Jaw and needle poses at the closure, in W, and the needle in the jaw frame, as they were
  /// when the stroke ended, before the contact moved the needle.
  Pose X_WT = Pose::Identity();
  Pose X_WN = Pose::Identity();
  Pose X_TN = Pose::Identity();
  /// The needle after the closure: seated when grasped (the held pose), else where the fingers
  /// left it (X_TN for the ideal model and for misses).
  Pose X_TN_seated = Pose::Identity();
  Pose X_WN_seated = Pose::Identity();

  // Contact model (all zero/false for the ideal model):
  /// The wedge squeezed the wire out past the fingers' ends (a miss).
  bool squeezed_out = false;
  /// Seating needed a pull on the assistant's grasp beyond its slip force, or a seat outside the
  /// jaw width: the wire slipped out (a miss).
  bool beyond_compliance = false;
  /// Seating turned the needle in the assistant's jaws (its torque exceeded the slip torque).
  bool anchor_pivoted = false;
  /// Displacement of the gripped wire point and rotation of the needle from X_TN to
  /// X_TN_seated. Units: m, rad.
  double seat_displacement_m = 0.0;
  double seat_rotation_rad = 0.0;
  /// Force and torque on the assistant's grasp in the seated pose. Units: N, N*m.
  double anchor_force_n = 0.0;
  double anchor_torque_nm = 0.0;
  /// Jaw angle at which the fingers stop on the seated wire. Unit: rad.
  double clamped_jaw_angle_rad = 0.0;
  /// Since the previous closure: ticks on which a finger pushed the needle, and pushes that
  /// went beyond the assistant's grasp compliance (the needle knocked in the grasper's jaws).
  int approach_push_ticks = 0;
  int approach_collisions = 0;

  // Valid when grasped (of the seated needle):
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
  /// and the wire surface at X_TN; 0 when they touch, for a grasp, and for wire the contact
  /// model lost at the jaws (squeezed out or slipped out: a near miss). Unit: m.
  double miss_distance_m = 0.0;
  /// Arc length of the wire point nearest to the closed jaws. Unit: m.
  double nearest_arc_length_m = 0.0;
  /// Distance from the jaw tip (T's origin) to the wire surface, 0 when inside it. Unit: m.
  double tip_distance_m = 0.0;
};

/// The closure and its measurements, as a pure function of the needle pose in the jaw frame at
/// the end of the stroke, the widest opening of the stroke and the grasp holding the needle
/// (none: a free needle). Fills everything except `stamp`, `X_WT`, `X_WN`, `X_WN_seated` and
/// the approach counters.
GraspReport evaluate_jaw_closure(const Needle& needle, const JawConfig& jaw, const Pose& X_TN,
                                 double opening_rad,
                                 const std::optional<NeedleAnchor>& anchor = std::nullopt);

/// Result of pushing the needle out of the fingers.
struct FingerPush {
  /// The needle clear of both fingers, in T.
  Pose X_TN = Pose::Identity();
  /// A finger touched the wire and moved the needle.
  bool pushed = false;
  /// The push loaded the assistant's grasp beyond its slip force or torque.
  bool beyond_compliance = false;
};

/// Pushes the needle (about the anchor's spring; freely without one) out of the fingers open at
/// `jaw_angle_rad`, starting from X_TN_start; `X_TN_rest` is where the anchor holds it unloaded.
/// Allocation-free.
FingerPush push_out_of_fingers(const Needle& needle, const JawConfig& jaw, double jaw_angle_rad,
                               const Pose& X_TN_rest, const Pose& X_TN_start,
                               const std::optional<NeedleAnchor>& anchor);

/// Deepest penetration of the wire into either finger open at `jaw_angle_rad` (0 when clear).
/// Unit: m.
double finger_penetration(const Needle& needle, const JawConfig& jaw, double jaw_angle_rad,
                          const Pose& X_TN);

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

  /// Who holds the needle (the assistant's grasp) or nothing (a free needle). Default none.
  void set_anchor(const std::optional<NeedleAnchor>& anchor) { anchor_ = anchor; }

  /// Feeds the jaw pose X_WT, the jaw angle and where the needle would be without the
  /// instrument (X_WN, its holder's pose) at `now`; returns the event of this tick, if any. A
  /// non-finite angle or pose is ignored. With the contact model, fingers that touch a needle
  /// they do not hold push it (outside a closing stroke; see X_WN()).
  std::optional<GraspEvent> update(Timestamp now, const Pose& X_WT, double jaw_angle_rad,
                                   const Pose& X_WN);

  /// The needle after this tick's contact: X_WN of the last update displaced by the fingers.
  /// Meaningful while !holds_needle().
  const Pose& X_WN() const { return X_WN_contact_; }
  /// Totals since construction: ticks on which a finger pushed the needle, and collisions
  /// (pushes beyond the assistant's grasp compliance, counted once per contact episode).
  int push_ticks() const { return push_ticks_total_; }
  int collisions() const { return collisions_total_; }

  bool jaws_open() const { return jaws_open_; }
  bool holds_needle() const { return holds_needle_; }
  /// The needle in the jaw frame, seated at the grasp; meaningful while holds_needle().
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
  std::optional<NeedleAnchor> anchor_;
  /// The push of the fingers, as a displacement of the needle in its unloaded frame.
  Pose X_NrestN_ = Pose::Identity();
  Pose X_WN_contact_ = Pose::Identity();
  bool in_collision_ = false;
  int push_ticks_ = 0;
  int collisions_ = 0;
  int push_ticks_total_ = 0;
  int collisions_total_ = 0;
};

}  // namespace needlepick::sim_world
