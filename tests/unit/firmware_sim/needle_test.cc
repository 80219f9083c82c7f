#include "firmware_sim/world/needle.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <random>
#include <stdexcept>

#include "scene_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_world;

namespace {

// Brute-force distance from p to the arc by dense sampling.
double brute_force_distance(const Needle& needle, const Vector3& p_N, double* s_best = nullptr) {
  constexpr int kSamples = 20001;
  double best = 1e9;
  for (int i = 0; i < kSamples; ++i) {
    const double s = needle.arc_length() * i / (kSamples - 1);
    const double d = (needle.point(s) - p_N).norm();
    if (d < best) {
      best = d;
      if (s_best != nullptr) *s_best = s;
    }
  }
  return best;
}

}  // namespace

TEST_CASE("Default needle is a 1/2 circle of 26 mm arc and 0.7 mm wire", "[firmware_sim][needle]") {
  const Needle needle;
  CHECK(needle.radius() == Approx(0.026 / std::numbers::pi).epsilon(1e-12));
  CHECK(needle.arc_angle() == Approx(std::numbers::pi));
  CHECK(needle.wire_radius() == Approx(0.00035));
  const double r = needle.radius();
  CHECK((needle.tip() - Vector3(0.0, -r, 0.0)).norm() < 1e-15);
  CHECK((needle.point(0.013) - Vector3(r, 0.0, 0.0)).norm() < 1e-15);
  CHECK((needle.tail() - Vector3(0.0, r, 0.0)).norm() < 1e-15);
  // Out-of-range arc lengths clamp to the ends.
  CHECK((needle.point(-1.0) - needle.tip()).norm() == 0.0);
  CHECK((needle.point(1.0) - needle.tail()).norm() == 0.0);
}

TEST_CASE("Arc length, tangent and normal agree with the sampled curve",
          "[firmware_sim][needle][property]") {
  NeedleConfig config;
  config.arc_fraction = GENERATE(0.25, 3.0 / 8.0, 0.5, 5.0 / 8.0, 1.0);
  config.arc_length_m = GENERATE(0.017, 0.026, 0.040);
  config.marker_fractions = {0.1, 0.45, 0.9};  // bands that fit on the shortest needle
  const Needle needle(config);
  CHECK(needle.radius() * needle.arc_angle() == Approx(config.arc_length_m).epsilon(1e-12));

  constexpr int kSteps = 20000;
  double length = 0.0;
  for (int i = 0; i < kSteps; ++i) {
    const double s0 = config.arc_length_m * i / kSteps;
    const double s1 = config.arc_length_m * (i + 1) / kSteps;
    length += (needle.point(s1) - needle.point(s0)).norm();
  }
  CHECK(length == Approx(config.arc_length_m).epsilon(1e-7));

  for (double u : {0.0, 0.1, 0.37, 0.5, 0.83, 1.0}) {
    const double s = u * config.arc_length_m;
    const double h = 1e-9;  // one-sided at the ends: error h/(2r), far below the tolerance
    const double a = std::max(0.0, s - h);
    const double b = std::min(config.arc_length_m, s + h);
    const Vector3 derivative = (needle.point(b) - needle.point(a)) / (b - a);
    CHECK((derivative - needle.tangent(s)).norm() < 1e-6);
    CHECK(needle.tangent(s).norm() == Approx(1.0));
    // The inward normal points at the centre, the origin of N.
    CHECK((needle.point(s) + needle.radius() * needle.normal(s)).norm() < 1e-15);
    const Pose X = needle.frenet_frame(s);
    CHECK(is_rotation(X.linear(), 1e-12));
    CHECK(X.linear().col(0).cross(X.linear().col(1)).isApprox(Vector3::UnitZ(), 1e-12));
  }
}

TEST_CASE("Closest point matches brute-force sampling", "[firmware_sim][needle][property]") {
  NeedleConfig config;
  config.arc_fraction = GENERATE(0.3, 0.5, 0.9, 1.0);
  const Needle needle(config);
  std::mt19937_64 rng(GENERATE(range(1, 21)));
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double r = needle.radius();
  for (int i = 0; i < 10; ++i) {
    const Vector3 p(2.0 * r * u(rng), 2.0 * r * u(rng), r * u(rng));
    double s_brute = 0.0;
    const double brute = brute_force_distance(needle, p, &s_brute);
    const ArcPoint c = needle.closest_point(p);
    // Exact answer: never worse than any sample, and within the sampling error of the best one.
    CHECK(c.centreline_distance_m <= brute + 1e-12);
    CHECK(c.centreline_distance_m >= brute - 1e-6);  // half a sample step
    CHECK(c.surface_distance_m == Approx(c.centreline_distance_m - needle.wire_radius()));
    CHECK((needle.point(c.s_m) - c.point).norm() < 1e-15);
    CHECK(c.fraction == Approx(c.s_m / needle.arc_length()));
    CHECK(c.s_m >= 0.0);
    CHECK(c.s_m <= needle.arc_length());
  }
}

TEST_CASE("Closest point of points on and off the arc", "[firmware_sim][needle]") {
  const Needle needle;
  const double r = needle.radius();
  for (double s : {0.0, 0.004, 0.013, 0.0201, 0.026}) {
    const ArcPoint on = needle.closest_point(needle.point(s));
    CHECK(on.s_m == Approx(s).margin(1e-12));
    CHECK(on.centreline_distance_m < 1e-12);
    // Straight out along the inward normal (inside the circle) by 1 mm.
    const ArcPoint in = needle.closest_point(needle.point(s) + 0.001 * needle.normal(s));
    CHECK(in.s_m == Approx(s).margin(1e-12));
    CHECK(in.centreline_distance_m == Approx(0.001));
  }
  // Beyond the tip (the empty half of the circle) the nearer end wins.
  CHECK(needle.closest_point(Vector3(-r, -0.1 * r, 0.0)).s_m == 0.0);
  CHECK(needle.closest_point(Vector3(-r, 0.1 * r, 0.0)).s_m == needle.arc_length());
  // On the axis every point is equally near; the distance is still exact.
  const ArcPoint axis = needle.closest_point(Vector3(0.0, 0.0, 0.003));
  CHECK(axis.centreline_distance_m == Approx(std::hypot(r, 0.003)));
}

TEST_CASE("Closest point in another frame round-trips through the pose",
          "[firmware_sim][needle][property]") {
  const Needle needle;
  std::mt19937_64 rng(GENERATE(range(100, 120)));
  const Pose X_AN = testing::random_pose(rng, 0.1);
  std::uniform_real_distribution<double> u(-0.02, 0.02);
  const Vector3 p_N(u(rng), u(rng), u(rng));
  const ArcPoint in_N = needle.closest_point(p_N);
  const ArcPoint in_A = needle.closest_point(X_AN, X_AN * p_N);
  CHECK(in_A.s_m == Approx(in_N.s_m).margin(1e-12));
  CHECK((in_A.point - X_AN * in_N.point).norm() < 1e-12);
  CHECK(in_A.centreline_distance_m == Approx(in_N.centreline_distance_m).margin(1e-12));
}

TEST_CASE("Marker bands sit on the arc at their configured arc lengths", "[firmware_sim][needle]") {
  NeedleConfig config;
  config.marker_fractions = {0.1, 0.45, 0.9};
  config.marker_band_length_m = 0.0025;
  const Needle needle(config);
  const std::array<MarkerId, 3> ids{MarkerId::kTip, MarkerId::kMiddle, MarkerId::kTail};
  for (std::size_t i = 0; i < ids.size(); ++i) {
    const MarkerBand band = needle.marker_band(ids[i]);
    CHECK(band.s_centre_m == Approx(config.marker_fractions[i] * config.arc_length_m));
    CHECK(band.s_end_m - band.s_begin_m == Approx(0.0025));
    const Vector3 c = needle.marker_centre(ids[i]);
    CHECK(c.norm() == Approx(needle.radius()));
    CHECK(c.z() == 0.0);
    const ArcPoint back = needle.closest_point(c);
    CHECK(back.s_m == Approx(band.s_centre_m).margin(1e-12));
  }
  std::mt19937_64 rng(7);
  const Pose X_WN = testing::random_pose(rng, 0.1);
  const auto centres_W = needle.marker_centres(X_WN);
  for (std::size_t i = 0; i < ids.size(); ++i) {
    CHECK((centres_W[i] - X_WN * needle.marker_centre(ids[i])).norm() < 1e-15);
  }
  // Tip, middle, tail are in order along the arc.
  CHECK((centres_W[0] - X_WN * needle.tip()).norm() < (centres_W[2] - X_WN * needle.tip()).norm());
}

TEST_CASE("Invalid needles are rejected", "[firmware_sim][needle]") {
  NeedleConfig c;
  c.arc_fraction = 0.0;
  CHECK_THROWS_AS(Needle(c), std::invalid_argument);
  c = {};
  c.arc_fraction = 1.2;
  CHECK_THROWS_AS(Needle(c), std::invalid_argument);
  c = {};
  c.wire_diameter_m = 0.01;  // thicker than the 8.3 mm radius
  CHECK_THROWS_AS(Needle(c), std::invalid_argument);
  c = {};
  c.marker_fractions = {0.5, 0.45, 0.8};  // out of order
  CHECK_THROWS_AS(Needle(c), std::invalid_argument);
  c = {};
  c.marker_fractions = {0.5, 0.55, 0.8};  // 2 mm bands 1.3 mm apart overlap
  CHECK_THROWS_AS(Needle(c), std::invalid_argument);
  c = {};
  c.marker_fractions = {0.01, 0.5, 0.8};  // band runs off the tip
  CHECK_THROWS_AS(Needle(c), std::invalid_argument);
  CHECK_NOTHROW(Needle(NeedleConfig{}));
}
