#include "firmware_sim/world/assistant_motion.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <random>
#include <stdexcept>

#include "firmware_sim/world/scene_config.h"

using namespace needlepick;
using namespace needlepick::sim_world;

namespace {

Timestamp at(double t_s) { return from_seconds(t_s); }

AssistantMotionConfig waypoints_without_tremor() {
  AssistantMotionConfig c;
  c.script = MotionScript::kWaypoints;
  c.tremor.enabled = false;
  return c;
}

bool inside(const Vector3& p, const Vector3& lo, const Vector3& hi, double margin) {
  return ((p.array() >= lo.array() - margin) && (p.array() <= hi.array() + margin)).all();
}

}  // namespace

TEST_CASE("Minimum-jerk profile: boundary values and derivatives", "[firmware_sim][motion]") {
  CHECK(min_jerk(0.0) == 0.0);
  CHECK(min_jerk(1.0) == Approx(1.0));
  CHECK(min_jerk(0.5) == Approx(0.5));
  CHECK(min_jerk_rate(0.0) == 0.0);
  CHECK(min_jerk_rate(1.0) == 0.0);
  CHECK(min_jerk_rate(0.5) == Approx(1.875));
  CHECK(min_jerk_acceleration(0.0) == 0.0);
  CHECK(min_jerk_acceleration(1.0) == 0.0);
  // Peak acceleration 10/sqrt(3) at tau = 1/2 - sqrt(3)/6.
  CHECK(min_jerk_acceleration(0.5 - std::sqrt(3.0) / 6.0) == Approx(10.0 / std::sqrt(3.0)));
  const double h = 1e-6;
  for (double tau = 0.05; tau < 1.0; tau += 0.1) {
    CHECK((min_jerk(tau + h) - min_jerk(tau - h)) / (2 * h) ==
          Approx(min_jerk_rate(tau)).margin(1e-6));
    CHECK((min_jerk_rate(tau + h) - min_jerk_rate(tau - h)) / (2 * h) ==
          Approx(min_jerk_acceleration(tau)).margin(1e-5));
  }
}

TEST_CASE("Facing orientation points the needle normal at the camera", "[firmware_sim][motion]") {
  const Pose X_WE = default_X_WE();
  const Vector3 p_W(0.05, 0.05, 0.035);
  const Rotation R = facing_rotation(p_W, X_WE);
  CHECK(is_rotation(R, 1e-12));
  CHECK(R.col(2).dot((X_WE.translation() - p_W).normalized()) == Approx(1.0));
  CHECK(R.col(0).z() > 0.0);  // the arc bows upwards
  const Rotation R30 = facing_rotation(p_W, X_WE, 0.5);
  CHECK(R30.col(2).isApprox(R.col(2), 1e-12));
  CHECK(rotation_angle_between(R, R30) == Approx(0.5));
}

TEST_CASE("Waypoint motion is deterministic per seed and independent of query order",
          "[firmware_sim][motion][property]") {
  const std::uint64_t seed = GENERATE(1ULL, 2ULL, 99ULL, 123456789ULL);
  AssistantMotionConfig config;  // tremor on
  AssistantMotion a(config, default_X_WE(), seed);
  AssistantMotion b(config, default_X_WE(), seed);
  AssistantMotion other(config, default_X_WE(), seed + 1);
  std::vector<MotionSample> forward;
  for (int i = 0; i <= 600; ++i) forward.push_back(a.sample(at(0.1 * i)));
  // b is queried backwards, starting far in the future.
  for (int i = 600; i >= 0; --i) {
    const MotionSample s = b.sample(at(0.1 * i));
    CHECK(s.X_WN.isApprox(forward[static_cast<std::size_t>(i)].X_WN, 1e-15));
    CHECK(s.moving == forward[static_cast<std::size_t>(i)].moving);
  }
  double largest_difference = 0.0;
  for (int i = 0; i <= 600; ++i) {
    largest_difference =
        std::max(largest_difference, (other.sample(at(0.1 * i)).X_WN.translation() -
                                      forward[static_cast<std::size_t>(i)].X_WN.translation())
                                         .norm());
  }
  CHECK(largest_difference > 0.005);
}

TEST_CASE("Tremor does not change the waypoints of a seed", "[firmware_sim][motion]") {
  AssistantMotionConfig with = waypoints_without_tremor();
  with.tremor.enabled = true;
  with.tremor.amplitude_m = 0.0003;
  AssistantMotion a(waypoints_without_tremor(), default_X_WE(), 5);
  AssistantMotion b(with, default_X_WE(), 5);
  for (int i = 0; i < 3000; ++i) {
    const Vector3 d =
        b.sample(at(0.01 * i)).X_WN.translation() - a.sample(at(0.01 * i)).X_WN.translation();
    CHECK(d.cwiseAbs().maxCoeff() <= 0.0003 + 1e-15);
  }
}

TEST_CASE("Waypoints stay inside the box and within the orientation bounds",
          "[firmware_sim][motion][property]") {
  const std::uint64_t seed = GENERATE(range(1, 11));
  AssistantMotionConfig config = waypoints_without_tremor();
  config.waypoints.hold_min_s = 0.2;
  config.waypoints.hold_max_s = 1.0;
  AssistantMotion motion(config, default_X_WE(), static_cast<std::uint64_t>(seed));
  const WaypointConfig& w = config.waypoints;
  for (int i = 0; i <= 12000; ++i) {
    const MotionSample s = motion.sample(at(0.01 * i));
    REQUIRE(inside(s.X_WN.translation(), w.box_min_W, w.box_max_W, 1e-12));
    REQUIRE(is_rotation(s.X_WN.linear(), 1e-9));
  }
  // Every held pose is a waypoint: within the tilt and in-plane bounds of the nominal one.
  const Rotation& R0 = motion.X_WN_nominal().linear();
  int holds = 0;
  for (const auto& seg : motion.segments()) {
    if (seg.moving) continue;
    ++holds;
    const Rotation& R = seg.X_WN_to.linear();
    const double tilt = std::acos(std::clamp(R.col(2).dot(R0.col(2)), -1.0, 1.0));
    CHECK(tilt <= w.max_tilt_rad + 1e-9);
    // Rotation about the normal: undo the tilt (the smallest rotation taking z_N back) first.
    const Rotation untilt =
        Eigen::Quaterniond::FromTwoVectors(R.col(2), R0.col(2)).toRotationMatrix() * R;
    CHECK(rotation_angle_between(untilt, R0) <= w.max_in_plane_rad + w.max_tilt_rad + 1e-9);
  }
  CHECK(holds > 20);
}

TEST_CASE("Minimum-jerk transitions have bounded, continuous velocity and acceleration",
          "[firmware_sim][motion][property]") {
  const std::uint64_t seed = GENERATE(range(20, 26));
  AssistantMotionConfig config = waypoints_without_tremor();
  AssistantMotion motion(config, default_X_WE(), static_cast<std::uint64_t>(seed));
  const WaypointConfig& w = config.waypoints;
  const double dt = 0.001;
  // Peak speed of a minimum-jerk move is 1.875 times its average, and the duration rule keeps
  // the average at or below the configured speed; the peak acceleration is 10/sqrt(3) d/T^2.
  const double v_max = 1.875 * w.speed_m_s;
  const double a_max = 10.0 / std::sqrt(3.0) * w.speed_m_s / w.min_move_s;
  Vector3 p_prev = motion.sample(at(0.0)).X_WN.translation();
  Vector3 v_prev = Vector3::Zero();
  double v_peak = 0.0;
  for (int i = 1; i <= 40000; ++i) {
    const double t = dt * i;
    const MotionSample s = motion.sample(at(t));
    const Vector3 v = (s.X_WN.translation() - p_prev) / dt;
    const Vector3 a = (v - v_prev) / dt;
    REQUIRE(v.norm() <= v_max * (1.0 + 1e-3));
    REQUIRE(a.norm() <= a_max * 1.01 + 1e-6);
    // The analytic velocity matches the motion (to the finite-difference error).
    REQUIRE((s.v_W - v).norm() <= 0.5 * dt * a_max * 1.01 + 1e-9);
    REQUIRE(s.w_W.norm() <= 1.875 * w.angular_speed_rad_s * (1.0 + 1e-6));
    v_peak = std::max(v_peak, v.norm());
    p_prev = s.X_WN.translation();
    v_prev = v;
  }
  CHECK(v_peak > 0.2 * v_max);  // it did move
  // Segments chain: each transition starts where the previous ended, from rest.
  const auto& segments = motion.segments();
  for (std::size_t i = 1; i < segments.size(); ++i) {
    CHECK(segments[i].t_begin_s == segments[i - 1].t_end_s);
    CHECK(segments[i].X_WN_from.isApprox(segments[i - 1].X_WN_to, 1e-15));
  }
}

TEST_CASE("Holds are still and transitions move", "[firmware_sim][motion]") {
  AssistantMotionConfig config = waypoints_without_tremor();
  AssistantMotion motion(config, default_X_WE(), 3);
  motion.sample(at(60.0));
  for (const auto& seg : motion.segments()) {
    if (seg.t_end_s > 60.0) break;
    const double mid = 0.5 * (seg.t_begin_s + seg.t_end_s);
    const MotionSample s = motion.sample(at(mid));
    CHECK(s.moving == seg.moving);
    if (!seg.moving) {
      CHECK(s.v_W.norm() == 0.0);
      CHECK(motion.sample(at(seg.t_begin_s + 1e-3)).X_WN.isApprox(s.X_WN, 1e-12));
    } else {
      CHECK(s.v_W.norm() > 0.0);
    }
  }
  // The initial hold is at the nominal pose.
  CHECK(motion.sample(at(0.5)).X_WN.isApprox(motion.X_WN_nominal(), 1e-15));
  CHECK_FALSE(motion.sample(at(0.5)).moving);
}

TEST_CASE("Keyframe script passes through its keyframes", "[firmware_sim][motion]") {
  AssistantMotionConfig config;
  config.script = MotionScript::kKeyframes;
  config.tremor.enabled = false;
  config.keyframes = {{1.0, Vector3(0.04, 0.05, 0.03), Vector3::Zero()},
                      {3.0, Vector3(0.06, 0.04, 0.04), Vector3(0.0, 0.0, 0.3)},
                      {4.0, Vector3(0.06, 0.04, 0.04), Vector3(0.0, 0.0, 0.3)}};
  AssistantMotion motion(config, default_X_WE(), 1);
  const Rotation& R0 = motion.X_WN_nominal().linear();
  CHECK(motion.sample(at(0.0)).X_WN.translation().isApprox(Vector3(0.04, 0.05, 0.03)));
  CHECK_FALSE(motion.sample(at(0.5)).moving);
  const MotionSample k1 = motion.sample(at(3.0));
  CHECK(k1.X_WN.translation().isApprox(Vector3(0.06, 0.04, 0.04), 1e-12));
  CHECK(rotation_angle_between(k1.X_WN.linear(), R0) == Approx(0.3));
  // Rotation vector in N about z_N: the normal is unchanged.
  CHECK(k1.X_WN.linear().col(2).isApprox(R0.col(2), 1e-12));
  const MotionSample half = motion.sample(at(2.0));
  CHECK(half.moving);
  CHECK(half.X_WN.translation().isApprox(Vector3(0.05, 0.045, 0.035), 1e-12));
  CHECK(rotation_angle_between(half.X_WN.linear(), R0) == Approx(0.15));
  // Equal consecutive keyframes hold; after the last the pose stays.
  CHECK_FALSE(motion.sample(at(3.5)).moving);
  CHECK(motion.sample(at(100.0)).X_WN.isApprox(k1.X_WN, 1e-12));
  CHECK_FALSE(motion.sample(at(100.0)).moving);
}

TEST_CASE("Hold script stays at the nominal pose, tremor stays within its amplitude",
          "[firmware_sim][motion]") {
  AssistantMotionConfig config;
  config.script = MotionScript::kHold;
  config.tremor.amplitude_m = 0.00025;
  config.tremor.min_frequency_hz = 6.0;
  config.tremor.max_frequency_hz = 10.0;
  AssistantMotion motion(config, default_X_WE(), 11);
  const Vector3 p0 = motion.X_WN_nominal().translation();
  double peak = 0.0;
  double peak_speed = 0.0;
  Vector3 mean = Vector3::Zero();
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const MotionSample s = motion.sample(at(0.001 * i));
    const Vector3 d = s.X_WN.translation() - p0;
    CHECK_FALSE(s.moving);  // tremor is not motion
    peak = std::max(peak, d.cwiseAbs().maxCoeff());
    peak_speed = std::max(peak_speed, s.v_W.cwiseAbs().maxCoeff());
    mean += d / n;
    CHECK(s.X_WN.linear().isApprox(motion.X_WN_nominal().linear(), 1e-15));
  }
  CHECK(peak <= 0.00025 + 1e-15);
  CHECK(peak > 0.3 * 0.00025);
  // Band-limited: no faster than the top of the band allows.
  CHECK(peak_speed <= 2.0 * std::numbers::pi * 10.0 * 0.00025 + 1e-12);
  CHECK(mean.norm() < 0.05 * 0.00025);  // zero-mean sinusoids, averaged over 20 s

  config.tremor.enabled = false;
  AssistantMotion still(config, default_X_WE(), 11);
  CHECK(still.sample(at(1.234)).X_WN.isApprox(still.X_WN_nominal(), 0.0));
}

TEST_CASE("Invalid motion configs are rejected", "[firmware_sim][motion]") {
  AssistantMotionConfig c;
  c.waypoints.box_max_W.x() = c.waypoints.box_min_W.x();
  CHECK_THROWS_AS(AssistantMotion(c, default_X_WE(), 1), std::invalid_argument);
  c = {};
  c.script = MotionScript::kKeyframes;
  CHECK_THROWS_AS(AssistantMotion(c, default_X_WE(), 1), std::invalid_argument);
  c.keyframes = {{2.0, Vector3(0.05, 0.05, 0.03), Vector3::Zero()},
                 {1.0, Vector3(0.05, 0.05, 0.03), Vector3::Zero()}};
  CHECK_THROWS_AS(AssistantMotion(c, default_X_WE(), 1), std::invalid_argument);
  c = {};
  c.tremor.max_frequency_hz = 1.0;  // below min
  CHECK_THROWS_AS(AssistantMotion(c, default_X_WE(), 1), std::invalid_argument);
}
