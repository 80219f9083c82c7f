#include "firmware_sim/world/assistant_motion.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <utility>

namespace needlepick::sim_world {
namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();

// Independent random streams per purpose, so that switching tremor on or off (or changing its
// component count) leaves the waypoints of a seed unchanged.
constexpr std::uint64_t kWaypointStream = 0x77617970ULL;
constexpr std::uint64_t kTremorStream = 0x7472656dULL;

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30U)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27U)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31U);
}

std::uint64_t stream_seed(std::uint64_t seed, std::uint64_t stream) {
  return splitmix64(seed ^ splitmix64(stream));
}

// std::uniform_real_distribution differs between standard libraries; this does not, so a seed
// means the same scene everywhere.
double unit_uniform(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11U) * 0x1.0p-53; }

Pose make_pose(const Rotation& R, const Vector3& p) {
  Pose X = Pose::Identity();
  X.linear() = R;
  X.translation() = p;
  return X;
}

}  // namespace

double min_jerk(double tau) {
  const double t = std::clamp(tau, 0.0, 1.0);
  return t * t * t * (10.0 + t * (-15.0 + 6.0 * t));
}

double min_jerk_rate(double tau) {
  const double t = std::clamp(tau, 0.0, 1.0);
  return 30.0 * t * t * (1.0 - t) * (1.0 - t);
}

double min_jerk_acceleration(double tau) {
  const double t = std::clamp(tau, 0.0, 1.0);
  return 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t);
}

void validate(const AssistantMotionConfig& c) {
  const WaypointConfig& w = c.waypoints;
  if (!c.p_W_nominal.allFinite()) throw std::invalid_argument("nominal position must be finite");
  if (c.script == MotionScript::kWaypoints) {
    if (!(w.box_min_W.array() < w.box_max_W.array()).all()) {
      throw std::invalid_argument("waypoint box_min must be below box_max on every axis");
    }
    if (!(w.speed_m_s > 0.0) || !(w.angular_speed_rad_s > 0.0)) {
      throw std::invalid_argument("waypoint speeds must be > 0");
    }
    if (!(w.min_move_s > 0.0)) throw std::invalid_argument("waypoint min_move_s must be > 0");
    if (!(w.hold_min_s >= 0.0 && w.hold_max_s >= w.hold_min_s)) {
      throw std::invalid_argument("waypoint holds need 0 <= hold_min_s <= hold_max_s");
    }
    if (w.first_hold_min_s >= 0.0 && !(w.first_hold_max_s >= w.first_hold_min_s)) {
      throw std::invalid_argument("waypoint first hold needs first_hold_min_s <= first_hold_max_s");
    }
    if (!(w.initial_hold_s >= 0.0)) {
      throw std::invalid_argument("waypoint initial_hold_s must be >= 0");
    }
    if (!(w.max_tilt_rad >= 0.0 && w.max_tilt_rad <= 0.5 * std::numbers::pi) ||
        !(w.max_in_plane_rad >= 0.0 && w.max_in_plane_rad <= std::numbers::pi)) {
      throw std::invalid_argument("waypoint orientation bounds out of range");
    }
  }
  if (c.script == MotionScript::kKeyframes) {
    if (c.keyframes.empty()) throw std::invalid_argument("keyframe script needs keyframes");
    for (std::size_t i = 0; i < c.keyframes.size(); ++i) {
      const Keyframe& k = c.keyframes[i];
      if (!(k.t_s >= 0.0) || !k.p_W.allFinite() || !k.rotation_N.allFinite()) {
        throw std::invalid_argument("keyframe " + std::to_string(i) + " is not finite");
      }
      if (i > 0 && !(k.t_s > c.keyframes[i - 1].t_s)) {
        throw std::invalid_argument("keyframe " + std::to_string(i) +
                                    " must come after the previous one");
      }
    }
  }
  const TremorConfig& t = c.tremor;
  if (t.enabled) {
    if (!(t.amplitude_m >= 0.0)) throw std::invalid_argument("tremor amplitude must be >= 0");
    if (!(t.min_frequency_hz > 0.0 && t.max_frequency_hz >= t.min_frequency_hz)) {
      throw std::invalid_argument("tremor band needs 0 < min_frequency_hz <= max_frequency_hz");
    }
    if (t.components < 1) throw std::invalid_argument("tremor needs at least one component");
  }
}

Rotation facing_rotation(const Vector3& p_W, const Pose& X_WE, double in_plane_rad) {
  Vector3 z = X_WE.translation() - p_W;
  if (z.norm() < 1e-12) z = -X_WE.linear().col(2);
  z.normalize();
  // Up projected onto the needle plane; a camera straight above makes up useless, so fall back
  // on x_W.
  Vector3 x = Vector3::UnitZ() - Vector3::UnitZ().dot(z) * z;
  if (x.norm() < 1e-6) x = Vector3::UnitX() - Vector3::UnitX().dot(z) * z;
  x.normalize();
  Rotation R;
  R.col(0) = x;
  R.col(1) = z.cross(x);
  R.col(2) = z;
  return R * Eigen::AngleAxisd(in_plane_rad, Vector3::UnitZ()).toRotationMatrix();
}

Tremor::Tremor(const TremorConfig& config, std::uint64_t seed) {
  if (!config.enabled || config.amplitude_m <= 0.0) return;
  std::mt19937_64 rng(seed);
  for (int axis = 0; axis < 3; ++axis) {
    std::vector<Component> axis_components;
    double weight_sum = 0.0;
    for (int k = 0; k < config.components; ++k) {
      Component c;
      c.axis = axis;
      const double f = config.min_frequency_hz +
                       (config.max_frequency_hz - config.min_frequency_hz) * unit_uniform(rng);
      c.omega_rad_s = 2.0 * std::numbers::pi * f;
      c.phase_rad = 2.0 * std::numbers::pi * unit_uniform(rng);
      c.amplitude_m = 0.5 + 0.5 * unit_uniform(rng);  // a weight until normalised below
      weight_sum += c.amplitude_m;
      axis_components.push_back(c);
    }
    // Amplitudes sum to the peak, so the tremor can never exceed it.
    for (Component& c : axis_components) {
      c.amplitude_m *= config.amplitude_m / weight_sum;
      components_.push_back(c);
    }
  }
}

Vector3 Tremor::offset(double t_s) const {
  Vector3 d = Vector3::Zero();
  for (const Component& c : components_) {
    d[c.axis] += c.amplitude_m * std::sin(c.omega_rad_s * t_s + c.phase_rad);
  }
  return d;
}

Vector3 Tremor::velocity(double t_s) const {
  Vector3 v = Vector3::Zero();
  for (const Component& c : components_) {
    v[c.axis] += c.amplitude_m * c.omega_rad_s * std::cos(c.omega_rad_s * t_s + c.phase_rad);
  }
  return v;
}

AssistantMotion::AssistantMotion(AssistantMotionConfig config, const Pose& X_WE, std::uint64_t seed)
    : config_(std::move(config)),
      tremor_(config_.tremor, stream_seed(seed, kTremorStream)),
      rng_(stream_seed(seed, kWaypointStream)) {
  validate(config_);
  const Rotation R_nominal = config_.R_WN_nominal.value_or(
      facing_rotation(config_.p_W_nominal, X_WE, config_.in_plane_rad));
  X_WN_nominal_ = make_pose(R_nominal, config_.p_W_nominal);

  switch (config_.script) {
    case MotionScript::kHold:
      segments_.push_back({0.0, kInfinity, X_WN_nominal_, X_WN_nominal_, false});
      break;
    case MotionScript::kWaypoints:
      segments_.push_back(
          {0.0, config_.waypoints.initial_hold_s, X_WN_nominal_, X_WN_nominal_, false});
      break;
    case MotionScript::kKeyframes: {
      std::vector<Pose> poses;
      for (const Keyframe& k : config_.keyframes) {
        poses.push_back(make_pose(R_nominal * rotation_exp(k.rotation_N), k.p_W));
      }
      const auto& keys = config_.keyframes;
      segments_.push_back({0.0, keys.front().t_s, poses.front(), poses.front(), false});
      for (std::size_t i = 1; i < keys.size(); ++i) {
        const bool moves = !poses[i].isApprox(poses[i - 1], 1e-12);
        segments_.push_back({keys[i - 1].t_s, keys[i].t_s, poses[i - 1], poses[i], moves});
      }
      segments_.push_back({keys.back().t_s, kInfinity, poses.back(), poses.back(), false});
      break;
    }
  }
}

double AssistantMotion::uniform(double lo, double hi) {
  return lo + (hi - lo) * unit_uniform(rng_);
}

Pose AssistantMotion::random_waypoint() {
  const WaypointConfig& w = config_.waypoints;
  Vector3 p;
  for (int i = 0; i < 3; ++i) p[i] = uniform(w.box_min_W[i], w.box_max_W[i]);
  const double in_plane = uniform(-w.max_in_plane_rad, w.max_in_plane_rad);
  const double tilt = uniform(0.0, w.max_tilt_rad);
  const double tilt_direction = uniform(0.0, 2.0 * std::numbers::pi);
  // Rotating about z_N first leaves the normal alone; the tilt about an in-plane axis then turns
  // the normal by exactly `tilt`, which is what the bound promises.
  const Rotation R =
      X_WN_nominal_.linear() * Eigen::AngleAxisd(in_plane, Vector3::UnitZ()).toRotationMatrix() *
      Eigen::AngleAxisd(tilt, Vector3(std::cos(tilt_direction), std::sin(tilt_direction), 0.0))
          .toRotationMatrix();
  return make_pose(R, p);
}

void AssistantMotion::append(const Pose& to, double duration_s, bool moving) {
  const Segment& last = segments_.back();
  segments_.push_back({last.t_end_s, last.t_end_s + duration_s, last.X_WN_to, to, moving});
}

void AssistantMotion::extend_to(double t_s) {
  const WaypointConfig& w = config_.waypoints;
  while (segments_.back().t_end_s <= t_s) {
    const Pose from = segments_.back().X_WN_to;
    const Pose to = random_waypoint();
    const double distance = (to.translation() - from.translation()).norm();
    const double angle = rotation_angle_between(from.linear(), to.linear());
    const double duration =
        std::max({w.min_move_s, distance / w.speed_m_s, angle / w.angular_speed_rad_s});
    append(to, duration, true);
    const bool first = transitions_++ == 0 && w.first_hold_min_s >= 0.0;
    const double hold = first ? uniform(w.first_hold_min_s, w.first_hold_max_s)
                              : uniform(w.hold_min_s, w.hold_max_s);
    // A zero-length hold would leave an empty segment; the next transition then starts at once.
    if (hold > 0.0) append(to, hold, false);
  }
}

MotionSample AssistantMotion::sample(Timestamp t) {
  const double t_s = std::max(0.0, to_seconds(t));
  if (config_.script == MotionScript::kWaypoints) extend_to(t_s);

  const auto it = std::upper_bound(segments_.begin(), segments_.end(), t_s,
                                   [](double v, const Segment& s) { return v < s.t_end_s; });
  const Segment& seg = it == segments_.end() ? segments_.back() : *it;

  MotionSample out;
  out.moving = seg.moving;
  if (!seg.moving) {
    out.X_WN = seg.X_WN_to;
  } else {
    const double duration = seg.t_end_s - seg.t_begin_s;
    const double tau = (t_s - seg.t_begin_s) / duration;
    const double s = min_jerk(tau);
    const double s_dot = min_jerk_rate(tau) / duration;
    const Vector3 dp = seg.X_WN_to.translation() - seg.X_WN_from.translation();
    const Eigen::Quaterniond q_from(seg.X_WN_from.linear());
    const Eigen::Quaterniond q_to(seg.X_WN_to.linear());
    // Relative rotation in the start frame: R(s) = R_from * Exp(s * angle * axis).
    const Eigen::AngleAxisd relative(q_from.inverse() * q_to);
    out.X_WN =
        make_pose(q_from.slerp(s, q_to).toRotationMatrix(), seg.X_WN_from.translation() + s * dp);
    out.v_W = s_dot * dp;
    out.w_W = seg.X_WN_from.linear() * relative.axis() * (relative.angle() * s_dot);
  }
  out.X_WN.translation() += tremor_.offset(t_s);
  out.v_W += tremor_.velocity(t_s);
  return out;
}

}  // namespace needlepick::sim_world
