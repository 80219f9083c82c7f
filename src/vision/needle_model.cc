#include "vision/needle_model.h"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace needlepick {

std::string_view marker_name(MarkerId id) {
  switch (id) {
    case MarkerId::kTip:
      return "tip";
    case MarkerId::kMiddle:
      return "middle";
    case MarkerId::kTail:
      return "tail";
  }
  return "unknown";
}

NeedleModel::NeedleModel(const NeedleModelConfig& config) : config_(config) {
  auto fail = [](const std::string& field, const std::string& problem) {
    throw std::invalid_argument("needle model: " + field + ": " + problem);
  };
  if (!(config.arc_length_m > 0.0 && config.arc_length_m < 0.2)) {
    fail("arc_length_m", "must be in (0, 0.2) m");
  }
  if (!(config.arc_fraction > 0.0 && config.arc_fraction <= 1.0)) {
    fail("arc_fraction", "must be in (0, 1]");
  }
  if (!(config.wire_diameter_m > 0.0 && config.wire_diameter_m < 0.01)) {
    fail("wire_diameter_m", "must be in (0, 0.01) m");
  }
  if (!(config.marker_band_length_m > 0.0 &&
        config.marker_band_length_m < config.arc_length_m / 3.0)) {
    fail("marker_band_length_m", "must be positive and shorter than a third of the arc");
  }
  if (!(config.grasp_arc_fraction >= 0.0 && config.grasp_arc_fraction <= 1.0)) {
    fail("grasp_arc_fraction", "must be in [0, 1]");
  }
  arc_angle_rad_ = 2.0 * std::numbers::pi * config.arc_fraction;
  radius_m_ = config.arc_length_m / arc_angle_rad_;

  const double half_band = 0.5 * config.marker_band_length_m / config.arc_length_m;
  double previous_end = 0.0;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    const double s = config.marker_arc_fractions[i];
    if (!(s - half_band >= previous_end && s + half_band <= 1.0)) {
      fail("marker_arc_fractions",
           "bands must lie on the wire, in tip-to-tail order, without overlapping");
    }
    previous_end = s + half_band;
    // Centroid of a uniform circular arc of half-angle a: distance r·sin(a)/a from the centre.
    const double a = 0.5 * config.marker_band_length_m / radius_m_;
    const double theta = -0.5 * arc_angle_rad_ + s * arc_angle_rad_;
    const double rho = radius_m_ * std::sin(a) / a;
    markers_N_[i] = Vector3(rho * std::cos(theta), rho * std::sin(theta), 0.0);
  }
  const double d_tm = marker_distance_m(MarkerId::kTip, MarkerId::kMiddle);
  const double d_mt = marker_distance_m(MarkerId::kMiddle, MarkerId::kTail);
  const double d_tt = marker_distance_m(MarkerId::kTip, MarkerId::kTail);
  if (std::abs(d_tm - d_mt) < kMinMarkerDistanceSeparation_m ||
      std::abs(d_tm - d_tt) < kMinMarkerDistanceSeparation_m ||
      std::abs(d_mt - d_tt) < kMinMarkerDistanceSeparation_m) {
    fail("marker_arc_fractions",
         "the three marker distances must differ by at least 1 mm, or tip and tail cannot be "
         "told apart");
  }
}

Vector3 NeedleModel::point_N(double s) const {
  const double theta = -0.5 * arc_angle_rad_ + s * arc_angle_rad_;
  return Vector3(radius_m_ * std::cos(theta), radius_m_ * std::sin(theta), 0.0);
}

Vector3 NeedleModel::tangent_N(double s) const {
  const double theta = -0.5 * arc_angle_rad_ + s * arc_angle_rad_;
  return Vector3(-std::sin(theta), std::cos(theta), 0.0);
}

double NeedleModel::marker_distance_m(MarkerId a, MarkerId b) const {
  return (marker_N(a) - marker_N(b)).norm();
}

Vector3 needle_point(const Pose& X_EN, const NeedleModel& model, double s) {
  return X_EN * model.point_N(s);
}

Vector3 needle_tangent(const Pose& X_EN, const NeedleModel& model, double s) {
  return X_EN.linear() * model.tangent_N(s);
}

Vector3 needle_grasp_point(const Pose& X_EN, const NeedleModel& model) {
  return needle_point(X_EN, model, model.config().grasp_arc_fraction);
}

NeedlePlane needle_plane(const Pose& X_EN) {
  NeedlePlane plane;
  plane.n_E = X_EN.linear().col(2);
  plane.offset_m = plane.n_E.dot(X_EN.translation());
  return plane;
}

}  // namespace needlepick
