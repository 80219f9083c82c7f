// The suturing needle of the simulated scene: a circular arc of round wire with three green marker
// bands. Pure geometry in the needle frame N; callers place it with a pose X_AN.
//
// Needle frame N (used by the renderer, the grasp model and the evaluation):
//   * origin at the centre of the circle, z_N the normal of the needle plane;
//   * the arc is parametrised by the arc length s in [0, L] (or the fraction u = s / L in [0, 1])
//     measured from the TIP, travelling counter-clockwise about z_N towards the TAIL;
//   * the point at s lies at the polar angle phi(s) = -Theta/2 + s/r, where Theta = L/r is the
//     arc angle, so the arc is symmetric about +x_N: x_N points from the centre to the middle of
//     the arc. For the default 1/2 circle the tip is at -r*y_N, the middle at +r*x_N and the tail
//     (where the suture attaches) at +r*y_N.
//   * at every s the Frenet frame (tangent t towards the tail, inward normal n towards the
//     centre, binormal = z_N) is right-handed.
// All lengths are metres and all angles radians.
#pragma once

#include <array>
#include <cstddef>

#include "core/frames.h"

namespace needlepick::sim_world {

inline constexpr std::size_t kMarkerCount = 3;

/// Which marker band, from the tip to the tail.
enum class MarkerId : std::size_t { kTip = 0, kMiddle = 1, kTail = 2 };

struct NeedleConfig {
  /// Fraction of a full circle that the arc spans, in (0, 1]. Default 0.5 (a 1/2-circle needle).
  double arc_fraction = 0.5;
  /// Length of the arc (the needle's centreline) from tip to tail. Unit: m. Default 0.026.
  double arc_length_m = 0.026;
  /// Diameter of the wire. Unit: m. Default 0.0007.
  double wire_diameter_m = 0.0007;
  /// Arc positions of the centres of the three green marker bands, as fractions of the arc length
  /// from the tip, strictly increasing (tip, middle, tail band). Default {0.08, 0.45, 0.95}:
  /// unequal gaps so that triangulated distances tell tip from tail (the vision model uses the same
  /// layout).
  std::array<double, kMarkerCount> marker_fractions{0.08, 0.45, 0.95};
  /// Length of each marker band along the arc. Unit: m. Default 0.002.
  double marker_band_length_m = 0.002;
};

/// Throws std::invalid_argument when the config is not a valid needle (bands off the arc or
/// overlapping, non-positive sizes, wire thicker than the circle).
void validate(const NeedleConfig& config);

/// One marker band: an interval of the arc painted green.
struct MarkerBand {
  /// Arc lengths from the tip of the band's start, centre and end. Unit: m.
  double s_begin_m = 0.0;
  double s_centre_m = 0.0;
  double s_end_m = 0.0;
};

/// Point of the arc nearest to a query point.
struct ArcPoint {
  /// Arc length from the tip of the nearest point. Unit: m.
  double s_m = 0.0;
  /// Same as a fraction of the arc length, in [0, 1].
  double fraction = 0.0;
  /// The nearest point on the centreline, in the frame of the query.
  Vector3 point = Vector3::Zero();
  /// Distance from the query to the centreline. Unit: m.
  double centreline_distance_m = 0.0;
  /// Distance from the query to the wire surface (centreline distance minus the wire radius;
  /// negative inside the wire). Unit: m.
  double surface_distance_m = 0.0;
};

/// A circular-arc needle. Immutable; cheap to copy.
class Needle {
 public:
  /// Throws std::invalid_argument for an invalid config (see `validate`).
  explicit Needle(NeedleConfig config = {});

  const NeedleConfig& config() const { return config_; }
  /// Radius of the centreline circle, L / (2*pi*arc_fraction). Unit: m.
  double radius() const { return radius_; }
  double arc_length() const { return config_.arc_length_m; }
  /// Angle Theta subtended by the arc. Unit: rad.
  double arc_angle() const { return arc_angle_; }
  double wire_radius() const { return 0.5 * config_.wire_diameter_m; }

  /// Polar angle in N of the point at arc length s (s is clamped to [0, L]). Unit: rad.
  double polar_angle(double s) const;
  /// Centreline point at arc length s (clamped to [0, L]), in N.
  Vector3 point(double s) const;
  /// Unit tangent at s, pointing towards the tail, in N.
  Vector3 tangent(double s) const;
  /// Unit inward normal at s (towards the centre), in N.
  Vector3 normal(double s) const;
  /// Frenet frame X_NA at s: origin on the centreline, x = tangent, y = inward normal, z = z_N.
  Pose frenet_frame(double s) const;

  Vector3 tip() const { return point(0.0); }
  /// The tail, where the suture attaches.
  Vector3 tail() const { return point(arc_length()); }

  /// Exact nearest point of the arc to p_N: the query is projected into the needle plane, its
  /// polar angle clamped to the arc (to the nearer end when outside).
  ArcPoint closest_point(const Vector3& p_N) const;
  /// Same for a point in frame A, given the needle pose X_AN; the result's point is in A.
  ArcPoint closest_point(const Pose& X_AN, const Vector3& p_A) const;

  MarkerBand marker_band(MarkerId id) const;
  /// Centre of a marker band: the centreline point at the band's centre arc length, in N.
  Vector3 marker_centre(MarkerId id) const;
  /// All three marker centres (tip, middle, tail) in frame A, given X_AN.
  std::array<Vector3, kMarkerCount> marker_centres(const Pose& X_AN = Pose::Identity()) const;

 private:
  double clamp_s(double s) const;

  NeedleConfig config_;
  double radius_ = 0.0;
  double arc_angle_ = 0.0;
};

}  // namespace needlepick::sim_world
