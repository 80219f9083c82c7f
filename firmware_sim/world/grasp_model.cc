#include "firmware_sim/world/grasp_model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>
#include <vector>

#include "firmware_sim/world/grasp_contact.h"

namespace needlepick::sim_world {
namespace {

using grasp_contact::anchor_load;
using grasp_contact::AnchorLoad;
using grasp_contact::Closing;
using grasp_contact::hinge_plane_stiffness;
using grasp_contact::kTouch_m;
using grasp_contact::seat_needle;
using grasp_contact::simulate_closing;

// A jaw angle this far below the widest opening of the stroke means the jaws are closing (the
// closure evaluation then owns the contact). Unit: rad.
constexpr double kClosingStroke_rad = 0.01;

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

// The longest run of arc samples satisfying `inside`, refined to machine precision; nullopt when
// no sample does.
template <typename Pred>
std::optional<std::pair<double, double>> longest_stretch(const Needle& needle, const Pose& X_TN,
                                                         const Pred& inside) {
  const Sampled arc = sample_arc(needle, X_TN);
  const std::size_t n = arc.s.size();
  std::size_t best_begin = 0;
  std::size_t best_end = 0;  // one past the last; empty when equal to best_begin
  for (std::size_t i = 0; i < n;) {
    if (!inside(arc.p_T[i])) {
      ++i;
      continue;
    }
    std::size_t j = i;
    while (j < n && inside(arc.p_T[j])) ++j;
    if (j - i > best_end - best_begin) {
      best_begin = i;
      best_end = j;
    }
    i = j;
  }
  if (best_end == best_begin) return std::nullopt;
  const auto captured = [&](double s) { return inside(X_TN * needle.point(s)); };
  const double s_begin =
      best_begin == 0 ? arc.s[0] : bisect(arc.s[best_begin - 1], arc.s[best_begin], captured);
  const double s_end =
      best_end == n ? arc.s[n - 1] : bisect(arc.s[best_end], arc.s[best_end - 1], captured);
  return std::make_pair(s_begin, s_end);
}

// The measurements of a grasp holding the stretch [s_begin, s_end] of the needle at X_TN.
void fill_grasp(const Needle& needle, const JawConfig& jaw, const Pose& X_TN, double s_begin,
                double s_end, GraspReport& r) {
  r.grasped = true;
  r.held_length_m = s_end - s_begin;
  r.arc_length_m = 0.5 * (s_begin + s_end);
  r.arc_fraction = r.arc_length_m / needle.arc_length();
  r.p_T_grasp = X_TN * needle.point(r.arc_length_m);
  r.centre_line_distance_m = distance_to_centre_line(r.p_T_grasp, jaw);
  r.n_T_needle = X_TN.linear().col(2);
  r.normal_to_jaw_axis_rad = std::acos(std::clamp(r.n_T_needle.z(), -1.0, 1.0));
  const Vector3 t_T = X_TN.linear() * needle.tangent(r.arc_length_m);
  r.tangent_to_jaw_axis_rad = std::acos(std::clamp(std::abs(t_T.z()), 0.0, 1.0));
}

GraspReport ideal_closure(const Needle& needle, const JawConfig& jaw, const Pose& X_TN,
                          double opening_rad) {
  GraspReport r;
  r.opening_rad = opening_rad;
  r.X_TN = X_TN;
  r.X_TN_seated = X_TN;
  const double half_opening = 0.5 * std::clamp(opening_rad, 0.0, 3.0);
  const double wire_radius = needle.wire_radius();
  const auto point_T = [&](double s) -> Vector3 { return X_TN * needle.point(s); };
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

  const auto stretch = longest_stretch(
      needle, X_TN, [&](const Vector3& p) { return in_wedge(p, jaw, half_opening, wire_radius); });
  if (stretch) fill_grasp(needle, jaw, X_TN, stretch->first, stretch->second, r);
  return r;
}

}  // namespace

void validate(const JawConfig& c) {
  if (!(c.length_m > 0.0)) throw std::invalid_argument("jaw length_m must be > 0");
  if (!(c.width_m > 0.0)) throw std::invalid_argument("jaw width_m must be > 0");
  if (!(c.open_above_rad > c.closed_below_rad)) {
    throw std::invalid_argument("jaw open_above_rad must be greater than closed_below_rad");
  }
  if (!(c.finger_thickness_m > 0.0)) {
    throw std::invalid_argument("jaw finger_thickness_m must be > 0");
  }
  if (!(c.friction_coefficient >= 0.0) || !std::isfinite(c.friction_coefficient)) {
    throw std::invalid_argument("jaw friction_coefficient must be finite and >= 0");
  }
}

void validate(const NeedleAnchor& a) {
  if (!(a.translational_stiffness_n_per_m > 0.0) ||
      !std::isfinite(a.translational_stiffness_n_per_m)) {
    throw std::invalid_argument("anchor translational_stiffness_n_per_m must be finite and > 0");
  }
  if (!(a.rotational_stiffness_nm_per_rad > 0.0) ||
      !std::isfinite(a.rotational_stiffness_nm_per_rad)) {
    throw std::invalid_argument("anchor rotational_stiffness_nm_per_rad must be finite and > 0");
  }
  if (!(a.slip_force_n > 0.0)) throw std::invalid_argument("anchor slip_force_n must be > 0");
  if (!(a.slip_torque_nm > 0.0)) throw std::invalid_argument("anchor slip_torque_nm must be > 0");
  if (!a.p_N.allFinite()) throw std::invalid_argument("anchor p_N must be finite");
}

GraspReport evaluate_jaw_closure(const Needle& needle, const JawConfig& jaw, const Pose& X_TN,
                                 double opening_rad, const std::optional<NeedleAnchor>& anchor) {
  GraspReport ideal = ideal_closure(needle, jaw, X_TN, opening_rad);
  if (!jaw.contact_model || !ideal.grasped) return ideal;

  // The wire point the fingers close on, in the hinge plane.
  GraspReport r = ideal;
  r.grasped = false;
  r.held_length_m = r.arc_length_m = r.arc_fraction = 0.0;
  const double s_grip = ideal.arc_length_m;
  const double half0 = 0.5 * std::clamp(opening_rad, 0.0, 3.0);
  const double wire_r = needle.wire_radius();
  const Vector3 p = X_TN * needle.point(s_grip);
  std::optional<Eigen::Matrix2d> K;
  if (anchor) K = hinge_plane_stiffness(*anchor, p - X_TN * anchor->p_N);
  const Closing closing = simulate_closing(Eigen::Vector2d(p.y(), p.z() + jaw.length_m), half0,
                                           wire_r, jaw.friction_coefficient, jaw.length_m, K);
  if (!closing.trapped) {
    r.squeezed_out = closing.squeezed_out;
    // A wire the fingers touched and lost is a near miss at the jaws.
    if (closing.squeezed_out) r.miss_distance_m = 0.0;
    return r;
  }

  const std::optional<Pose> seated =
      seat_needle(needle, X_TN, s_grip, closing.rho_seat_m - jaw.length_m, anchor);
  const Vector3 p_seat = seated ? Vector3(*seated * needle.point(s_grip)) : p;
  if (!seated || std::abs(p_seat.x()) > 0.5 * jaw.width_m) {
    r.beyond_compliance = true;
    r.miss_distance_m = 0.0;
    return r;
  }
  // The fingers stop on the seated wire: the smallest half-angle clear of every stretch of wire
  // that was between the faces at the widest opening.
  double half_clamp = std::asin(std::min(1.0, wire_r / closing.rho_seat_m));
  const Sampled arc = sample_arc(needle, *seated);
  for (const Vector3& q : arc.p_T) {
    const double rho = q.z() + jaw.length_m;
    // Beside the fingers' side faces the wire reaches their edges with the rest of its radius.
    const double beside = std::max(std::abs(q.x()) - 0.5 * jaw.width_m, 0.0);
    if (beside >= wire_r || rho < 0.0 || q.z() > 0.0) continue;
    if (std::abs(q.y()) > rho * std::tan(half0)) continue;
    const double reach = std::sqrt(wire_r * wire_r - beside * beside);
    const double dist = std::hypot(q.y(), rho);
    if (dist <= reach) continue;
    half_clamp = std::max(half_clamp, std::atan2(std::abs(q.y()), rho) + std::asin(reach / dist));
  }
  half_clamp = std::min(half_clamp, half0);
  r.clamped_jaw_angle_rad = 2.0 * half_clamp;
  // Wire the clamped fingers still overlap (at their ends and edges, or a second stretch between
  // them) is pushed clear, like the approach's collisions.
  Pose X_TN_held = *seated;
  if (finger_penetration(needle, jaw, r.clamped_jaw_angle_rad, X_TN_held) > kTouch_m) {
    X_TN_held =
        push_out_of_fingers(needle, jaw, r.clamped_jaw_angle_rad, X_TN, X_TN_held, anchor).X_TN;
    if (finger_penetration(needle, jaw, r.clamped_jaw_angle_rad, X_TN_held) > kTouch_m) {
      r.beyond_compliance = true;
      r.miss_distance_m = 0.0;
      return r;
    }
  }

  const Vector3 p_held = X_TN_held * needle.point(s_grip);
  r.seat_displacement_m = (p_held - p).norm();
  r.seat_rotation_rad = rotation_angle_between(X_TN_held.linear(), X_TN.linear());
  if (anchor) {
    const AnchorLoad load = anchor_load(*anchor, X_TN, X_TN_held);
    r.anchor_force_n = load.force_n;
    r.anchor_torque_nm = load.torque_nm;
    r.anchor_pivoted = load.torque_nm > anchor->slip_torque_nm;
    if (load.force_n > anchor->slip_force_n) {
      r.beyond_compliance = true;
      r.miss_distance_m = 0.0;
      return r;
    }
  }
  const auto stretch = longest_stretch(needle, X_TN_held, [&](const Vector3& q) {
    return in_wedge(q, jaw, half_clamp, wire_r + 1e-9);
  });
  if (!stretch) {
    r.beyond_compliance = true;
    r.miss_distance_m = 0.0;
    return r;
  }
  r.X_TN_seated = X_TN_held;
  r.miss_distance_m = 0.0;
  fill_grasp(needle, jaw, X_TN_held, stretch->first, stretch->second, r);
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

  // Fingers pushing a needle they do not hold (outside a closing stroke, which the closure
  // evaluates as a whole).
  if (jaw_.contact_model && !holds_needle_) {
    const bool closing = jaws_open_ && jaw_angle_rad < opening_rad_ - kClosingStroke_rad;
    if (!closing) {
      const Pose X_TW = X_WT.inverse();
      const Pose X_TN_rest = X_TW * X_WN;
      if (finger_penetration(needle_, jaw_, jaw_angle_rad, X_TN_rest) <= kTouch_m) {
        X_NrestN_ = Pose::Identity();
        in_collision_ = false;
      } else {
        const FingerPush push = push_out_of_fingers(needle_, jaw_, jaw_angle_rad, X_TN_rest,
                                                    X_TN_rest * X_NrestN_, anchor_);
        X_NrestN_ = X_TN_rest.inverse() * push.X_TN;
        if (push.pushed) {
          ++push_ticks_;
          ++push_ticks_total_;
        }
        if (push.beyond_compliance && !in_collision_) {
          ++collisions_;
          ++collisions_total_;
        }
        in_collision_ = push.beyond_compliance;
      }
    }
  }
  X_WN_contact_ = holds_needle_ ? X_WN : X_WN * X_NrestN_;

  if (jaws_open_) {
    opening_rad_ = std::max(opening_rad_, jaw_angle_rad);
    if (jaw_angle_rad >= jaw_.closed_below_rad) return std::nullopt;
    jaws_open_ = false;
    const Pose X_TN = X_WT.inverse() * X_WN_contact_;
    GraspReport report = evaluate_jaw_closure(needle_, jaw_, X_TN, opening_rad_, anchor_);
    report.stamp = now;
    report.X_WT = X_WT;
    report.X_WN = X_WN_contact_;
    report.X_WN_seated = X_WT * report.X_TN_seated;
    report.approach_push_ticks = push_ticks_;
    report.approach_collisions = collisions_;
    push_ticks_ = 0;
    collisions_ = 0;
    last_closure_ = report;
    if (report.grasped) {
      holds_needle_ = true;
      X_TN_ = report.X_TN_seated;
      X_NrestN_ = Pose::Identity();
      in_collision_ = false;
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

}  // namespace needlepick::sim_world
