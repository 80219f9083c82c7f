#include "firmware_sim/world/needle.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace needlepick::sim_world {

void validate(const NeedleConfig& c) {
  if (!(c.arc_fraction > 0.0 && c.arc_fraction <= 1.0)) {
    throw std::invalid_argument("needle arc_fraction must be in (0, 1]");
  }
  if (!(c.arc_length_m > 0.0)) throw std::invalid_argument("needle arc_length_m must be > 0");
  if (!(c.wire_diameter_m > 0.0)) {
    throw std::invalid_argument("needle wire_diameter_m must be > 0");
  }
  const double radius = c.arc_length_m / (2.0 * std::numbers::pi * c.arc_fraction);
  if (!(c.wire_diameter_m < radius)) {
    throw std::invalid_argument("needle wire_diameter_m must be smaller than the arc radius");
  }
  if (!(c.marker_band_length_m > 0.0)) {
    throw std::invalid_argument("needle marker_band_length_m must be > 0");
  }
  const double half_band = 0.5 * c.marker_band_length_m / c.arc_length_m;
  double previous_end = 0.0;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    const double u = c.marker_fractions[i];
    if (!(u - half_band >= previous_end - 1e-12 && u + half_band <= 1.0 + 1e-12)) {
      throw std::invalid_argument("needle marker band " + std::to_string(i) +
                                  " must lie on the arc, after the previous band");
    }
    previous_end = u + half_band;
  }
}

Needle::Needle(NeedleConfig config) : config_(config) {
  validate(config_);
  arc_angle_ = 2.0 * std::numbers::pi * config_.arc_fraction;
  radius_ = config_.arc_length_m / arc_angle_;
}

double Needle::clamp_s(double s) const { return std::clamp(s, 0.0, config_.arc_length_m); }

double Needle::polar_angle(double s) const { return -0.5 * arc_angle_ + clamp_s(s) / radius_; }

Vector3 Needle::point(double s) const {
  const double phi = polar_angle(s);
  return {radius_ * std::cos(phi), radius_ * std::sin(phi), 0.0};
}

Vector3 Needle::tangent(double s) const {
  const double phi = polar_angle(s);
  return {-std::sin(phi), std::cos(phi), 0.0};
}

Vector3 Needle::normal(double s) const {
  const double phi = polar_angle(s);
  return {-std::cos(phi), -std::sin(phi), 0.0};
}

Pose Needle::frenet_frame(double s) const {
  Pose X = Pose::Identity();
  X.linear().col(0) = tangent(s);
  X.linear().col(1) = normal(s);
  X.linear().col(2) = Vector3::UnitZ();
  X.translation() = point(s);
  return X;
}

ArcPoint Needle::closest_point(const Vector3& p_N) const {
  const double in_plane = std::hypot(p_N.x(), p_N.y());
  double s = 0.0;
  // On the axis of the circle every arc point is equally near; the middle is as good as any and
  // keeps the answer continuous for the symmetric arc.
  if (in_plane < 1e-15) {
    s = 0.5 * config_.arc_length_m;
  } else {
    // Angle measured from the tip, wrapped to [0, 2*pi): inside the arc when <= Theta.
    double from_tip = std::atan2(p_N.y(), p_N.x()) + 0.5 * arc_angle_;
    from_tip = std::fmod(from_tip, 2.0 * std::numbers::pi);
    if (from_tip < 0.0) from_tip += 2.0 * std::numbers::pi;
    if (from_tip <= arc_angle_) {
      s = from_tip * radius_;
    } else {
      // Outside the arc the distance grows with the angular distance, so the nearer end wins.
      s = (p_N - tip()).squaredNorm() <= (p_N - tail()).squaredNorm() ? 0.0 : config_.arc_length_m;
    }
  }
  ArcPoint out;
  out.s_m = clamp_s(s);
  out.fraction = out.s_m / config_.arc_length_m;
  out.point = point(out.s_m);
  out.centreline_distance_m = (p_N - out.point).norm();
  out.surface_distance_m = out.centreline_distance_m - wire_radius();
  return out;
}

ArcPoint Needle::closest_point(const Pose& X_AN, const Vector3& p_A) const {
  ArcPoint out = closest_point(X_AN.inverse() * p_A);
  out.point = X_AN * out.point;
  return out;
}

MarkerBand Needle::marker_band(MarkerId id) const {
  const double centre = config_.marker_fractions[static_cast<std::size_t>(id)] * arc_length();
  const double half = 0.5 * config_.marker_band_length_m;
  return {clamp_s(centre - half), centre, clamp_s(centre + half)};
}

Vector3 Needle::marker_centre(MarkerId id) const { return point(marker_band(id).s_centre_m); }

std::array<Vector3, kMarkerCount> Needle::marker_centres(const Pose& X_AN) const {
  return {X_AN * marker_centre(MarkerId::kTip), X_AN * marker_centre(MarkerId::kMiddle),
          X_AN * marker_centre(MarkerId::kTail)};
}

}  // namespace needlepick::sim_world
