// Geometry of the suturing needle and its three green marker bands.
//
// Needle frame N: origin at the centre of the needle's circle; z is the normal of the needle
// plane; x points from the centre to the midpoint of the arc (arc fraction 0.5); y = z × x, so
// that the tip lies on the -y side and the tail on the +y side. A point at arc fraction s
// (0 = tip, 1 = tail, measured along the wire) is
//   p_N(s) = r·[cos θ(s), sin θ(s), 0],  θ(s) = −Φ/2 + s·Φ,  Φ = 2π·arc_fraction,  r = L/Φ,
// where L is the arc length. Walking from tip to tail turns counter-clockwise about +z. This is
// the simulator's convention too (firmware_sim/needle.h), so estimates compare with ground truth
// directly.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "core/frames.h"

namespace needlepick {

/// The three markers, ordered from the needle tip to its tail.
enum class MarkerId : std::uint8_t { kTip = 0, kMiddle = 1, kTail = 2 };
inline constexpr std::size_t kMarkerCount = 3;
inline constexpr std::array<MarkerId, kMarkerCount> kAllMarkers = {
    MarkerId::kTip, MarkerId::kMiddle, MarkerId::kTail};
inline constexpr std::size_t index_of(MarkerId id) { return static_cast<std::size_t>(id); }
/// "tip", "middle" or "tail".
std::string_view marker_name(MarkerId id);

struct NeedleModelConfig {
  /// Length of the wire along the arc, tip to tail. Unit: m. Default 0.026 (26 mm).
  double arc_length_m = 0.026;
  /// Fraction of a full circle the needle spans; 0.5 is a half-circle needle. The radius is
  /// derived: r = arc_length / (2π·arc_fraction) (8.28 mm by default). Default 0.5.
  double arc_fraction = 0.5;
  /// Wire diameter. Unit: m. Default 0.0007.
  double wire_diameter_m = 0.0007;
  /// Centres of the tip, middle and tail marker bands, as fractions of the arc length from the
  /// tip, strictly increasing. The two gaps are deliberately unequal (0.37 vs 0.50 of the arc:
  /// chords 9.1 mm and 11.7 mm, tip–tail 16.2 mm) so that the triangulated distances tell the
  /// tip from the tail; the outer markers sit near the ends so that the middle one is ~6.5 mm
  /// off the tip–tail chord, the lever that fixes the plane normal (a symmetric 0.15/0.5/0.85
  /// layout could not identify tip and tail, and 0.10/0.40/0.85 leaves only 4.7 mm of lever).
  /// The bands leave the planned grasp point (2/3) and the assistant's hold point (0.25, see
  /// config/sim/scene.json) free. Default {0.08, 0.45, 0.95}.
  std::array<double, kMarkerCount> marker_arc_fractions{0.08, 0.45, 0.95};
  /// Length of each green band along the arc. Unit: m. Default 0.002.
  double marker_band_length_m = 0.002;
  /// Where the task grasps the needle, as a fraction of the arc length from the tip.
  /// Default 2/3.
  double grasp_arc_fraction = 2.0 / 3.0;
};

/// Smallest difference between the three pairwise marker distances that the model accepts, so
/// that identities follow from geometry. Unit: m.
inline constexpr double kMinMarkerDistanceSeparation_m = 0.001;

/// The needle model in frame N. Immutable after construction.
class NeedleModel {
 public:
  /// Throws std::invalid_argument naming the field when the configuration is inconsistent
  /// (bands overlapping or off the wire, marker distances too alike to identify tip and tail).
  explicit NeedleModel(const NeedleModelConfig& config = {});

  const NeedleModelConfig& config() const { return config_; }
  /// Unit: m.
  double radius_m() const { return radius_m_; }
  /// Φ, the angle the arc spans. Unit: rad.
  double arc_angle_rad() const { return arc_angle_rad_; }

  /// Point on the wire centreline at arc fraction `s` (0 tip, 1 tail), in N. Unit: m.
  Vector3 point_N(double s) const;
  /// Unit tangent at arc fraction `s`, pointing from the tip towards the tail, in N.
  Vector3 tangent_N(double s) const;
  /// The 3D centroid of a marker band in N: on the band's chord side of the arc, r·sin(α)/α
  /// from the centre (α = half the band angle), which is what image centroids measure.
  const Vector3& marker_N(MarkerId id) const { return markers_N_[index_of(id)]; }
  /// Distance between two marker centroids. Unit: m.
  double marker_distance_m(MarkerId a, MarkerId b) const;

 private:
  NeedleModelConfig config_;
  double radius_m_ = 0.0;
  double arc_angle_rad_ = 0.0;
  std::array<Vector3, kMarkerCount> markers_N_;
};

/// The needle plane in E: points p with n_E·p = offset_m. n_E is N's z axis.
struct NeedlePlane {
  Vector3 n_E = Vector3::UnitZ();
  double offset_m = 0.0;
  double signed_distance_m(const Vector3& p_E) const { return n_E.dot(p_E) - offset_m; }
};

/// Point on the needle at arc fraction `s`, in E (any frame the pose is expressed in).
Vector3 needle_point(const Pose& X_EN, const NeedleModel& model, double s);
/// Unit tangent (tip → tail) at arc fraction `s`, in E.
Vector3 needle_tangent(const Pose& X_EN, const NeedleModel& model, double s);
/// The grasp point of the model's config (default 2/3 of the length from the tip), in E.
Vector3 needle_grasp_point(const Pose& X_EN, const NeedleModel& model);
NeedlePlane needle_plane(const Pose& X_EN);

}  // namespace needlepick
