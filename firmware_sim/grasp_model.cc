#include "firmware_sim/grasp_model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace needlepick::firmware_sim {
namespace {

// Arc sampling step of the closure evaluation. Far below the wire radius, so no stretch of wire
// that enters the capture wedge (at least a wire diameter thick) falls between two samples; the
// interval ends and the nearest point are then refined to machine precision.
constexpr double kSampleStep_m = 2e-5;
constexpr int kRefineIterations = 60;

struct Sampled {
  std::vector<double> s;
  std::vector<Vector3> p_T;
};

Sampled sample_arc(const Needle& needle, const Pose& X_TN) {
  const int n = static_cast<int>(std::ceil(needle.arc_length() / kSampleStep_m)) + 1;
  Sampled out;
  out.s.reserve(static_cast<std::size_t>(n));
  out.p_T.reserve(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    const double s = needle.arc_length() * i / (n - 1);
    out.s.push_back(s);
    out.p_T.push_back(X_TN * needle.point(s));
  }
  return out;
}

bool in_wedge(const Vector3& p_T, const JawConfig& jaw, double half_opening, double wire_radius) {
  if (std::abs(p_T.x()) > 0.5 * jaw.width_m) return false;
  if (p_T.z() > 0.0 || p_T.z() < -jaw.length_m) return false;
  return std::abs(p_T.y()) <= (p_T.z() + jaw.length_m) * std::tan(half_opening) + wire_radius;
}

// Distance from p_T to the closed jaws, the rectangle |x| <= w/2, y = 0, -L <= z <= 0.
double distance_to_closed_jaws(const Vector3& p_T, const JawConfig& jaw) {
  const double dx = std::max(std::abs(p_T.x()) - 0.5 * jaw.width_m, 0.0);
  const double dz = std::max({p_T.z(), -jaw.length_m - p_T.z(), 0.0});
  return std::sqrt(dx * dx + p_T.y() * p_T.y() + dz * dz);
}

double distance_to_centre_line(const Vector3& p_T, const JawConfig& jaw) {
  const double dz = std::max({p_T.z(), -jaw.length_m - p_T.z(), 0.0});
  return std::sqrt(p_T.x() * p_T.x() + p_T.y() * p_T.y() + dz * dz);
}

// Boundary of the capture predicate between s_out (not captured) and s_in (captured).
template <typename Pred>
double bisect(double s_out, double s_in, const Pred& captured) {
  for (int i = 0; i < kRefineIterations; ++i) {
    const double mid = 0.5 * (s_out + s_in);
    (captured(mid) ? s_in : s_out) = mid;
  }
  return s_in;
}

// Golden-section minimum of f on [a, b].
template <typename F>
double golden_minimum(double a, double b, const F& f) {
  constexpr double kRatio = 0.6180339887498949;
  double c = b - kRatio * (b - a);
  double d = a + kRatio * (b - a);
  double fc = f(c);
  double fd = f(d);
  for (int i = 0; i < kRefineIterations; ++i) {
    if (fc < fd) {
      b = d;
      d = c;
      fd = fc;
      c = b - kRatio * (b - a);
      fc = f(c);
    } else {
      a = c;
      c = d;
      fc = fd;
      d = a + kRatio * (b - a);
      fd = f(d);
    }
  }
  return 0.5 * (a + b);
}

bool finite_pose(const Pose& X) { return X.matrix().allFinite(); }

}  // namespace

void validate(const JawConfig& c) {
  if (!(c.length_m > 0.0) || !(c.width_m > 0.0)) {
    throw std::invalid_argument("jaw length_m and width_m must be > 0");
  }
  if (!(c.open_above_rad > c.closed_below_rad)) {
    throw std::invalid_argument("jaw open_above_rad must be greater than closed_below_rad");
  }
}

GraspReport evaluate_jaw_closure(const Needle& needle, const JawConfig& jaw, const Pose& X_TN,
                                 double opening_rad) {
  GraspReport r;
  r.opening_rad = opening_rad;
  r.X_TN = X_TN;
  const double half_opening = 0.5 * std::clamp(opening_rad, 0.0, 3.0);
  const double wire_radius = needle.wire_radius();
  const auto point_T = [&](double s) -> Vector3 { return X_TN * needle.point(s); };
  const auto captured = [&](double s) {
    return in_wedge(point_T(s), jaw, half_opening, wire_radius);
  };
  const Sampled arc = sample_arc(needle, X_TN);
  const std::size_t n = arc.s.size();

  // Nearest approach of the wire to the closed jaws (reported for misses and grasps alike).
  std::size_t nearest = 0;
  double nearest_d = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < n; ++i) {
    const double d = distance_to_closed_jaws(arc.p_T[i], jaw);
    if (d < nearest_d) {
      nearest_d = d;
      nearest = i;
    }
  }
  const auto jaw_distance = [&](double s) { return distance_to_closed_jaws(point_T(s), jaw); };
  const double s_nearest = golden_minimum(arc.s[nearest == 0 ? 0 : nearest - 1],
                                          arc.s[std::min(nearest + 1, n - 1)], jaw_distance);
  if (jaw_distance(s_nearest) < nearest_d) {
    nearest_d = jaw_distance(s_nearest);
    r.nearest_arc_length_m = s_nearest;
  } else {
    r.nearest_arc_length_m = arc.s[nearest];
  }
  r.miss_distance_m = std::max(0.0, nearest_d - wire_radius);
  r.tip_distance_m =
      std::max(0.0, needle.closest_point(X_TN.inverse() * Vector3::Zero()).surface_distance_m);

  // The longest run of captured samples is the held stretch of wire.
  std::size_t best_begin = 0;
  std::size_t best_end = 0;  // one past the last; empty when equal to best_begin
  for (std::size_t i = 0; i < n;) {
    if (!in_wedge(arc.p_T[i], jaw, half_opening, wire_radius)) {
      ++i;
      continue;
    }
    std::size_t j = i;
    while (j < n && in_wedge(arc.p_T[j], jaw, half_opening, wire_radius)) ++j;
    if (j - i > best_end - best_begin) {
      best_begin = i;
      best_end = j;
    }
    i = j;
  }
  if (best_end == best_begin) return r;

  const double s_begin =
      best_begin == 0 ? arc.s[0] : bisect(arc.s[best_begin - 1], arc.s[best_begin], captured);
  const double s_end =
      best_end == n ? arc.s[n - 1] : bisect(arc.s[best_end], arc.s[best_end - 1], captured);
  r.grasped = true;
  r.held_length_m = s_end - s_begin;
  r.arc_length_m = 0.5 * (s_begin + s_end);
  r.arc_fraction = r.arc_length_m / needle.arc_length();
  r.p_T_grasp = point_T(r.arc_length_m);
  r.centre_line_distance_m = distance_to_centre_line(r.p_T_grasp, jaw);
  r.n_T_needle = X_TN.linear().col(2);
  r.normal_to_jaw_axis_rad = std::acos(std::clamp(r.n_T_needle.z(), -1.0, 1.0));
  const Vector3 t_T = X_TN.linear() * needle.tangent(r.arc_length_m);
  r.tangent_to_jaw_axis_rad = std::acos(std::clamp(std::abs(t_T.z()), 0.0, 1.0));
  return r;
}

GraspModel::GraspModel(Needle needle, JawConfig jaw) : needle_(std::move(needle)), jaw_(jaw) {
  validate(jaw_);
}

std::optional<GraspEvent> GraspModel::update(Timestamp now, const Pose& X_WT, double jaw_angle_rad,
                                             const Pose& X_WN) {
  if (!std::isfinite(jaw_angle_rad) || !finite_pose(X_WT) || !finite_pose(X_WN)) {
    return std::nullopt;
  }
  if (!initialised_) {
    // Starting between the thresholds counts as open: no closure is missed that way, and a
    // closure from a barely open jaw simply captures less.
    initialised_ = true;
    jaws_open_ = jaw_angle_rad >= jaw_.closed_below_rad;
    opening_rad_ = jaw_angle_rad;
  }

  if (jaws_open_) {
    opening_rad_ = std::max(opening_rad_, jaw_angle_rad);
    if (jaw_angle_rad >= jaw_.closed_below_rad) return std::nullopt;
    jaws_open_ = false;
    const Pose X_TN = X_WT.inverse() * X_WN;
    GraspReport report = evaluate_jaw_closure(needle_, jaw_, X_TN, opening_rad_);
    report.stamp = now;
    report.X_WT = X_WT;
    report.X_WN = X_WN;
    last_closure_ = report;
    if (report.grasped) {
      holds_needle_ = true;
      X_TN_ = X_TN;
      return GraspEvent{GraspEventType::kGrasped, report};
    }
    return GraspEvent{GraspEventType::kMissed, report};
  }

  if (jaw_angle_rad <= jaw_.open_above_rad) return std::nullopt;
  jaws_open_ = true;
  opening_rad_ = jaw_angle_rad;
  if (!holds_needle_) return std::nullopt;
  holds_needle_ = false;
  GraspReport report = last_closure_.value_or(GraspReport{});
  report.stamp = now;
  return GraspEvent{GraspEventType::kReleased, report};
}

}  // namespace needlepick::firmware_sim
