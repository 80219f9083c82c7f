#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "synthetic_scene.h"
#include "vision/needle_estimator.h"

namespace needlepick {
namespace {

Markers3d markers_at(const NeedleModel& model, const Pose& X_EN,
                     std::array<bool, 3> visible = {true, true, true}) {
  Markers3d m;
  for (MarkerId id : kAllMarkers) {
    const std::size_t i = index_of(id);
    if (!visible[i]) continue;
    m[i].valid = true;
    m[i].p_E = X_EN * model.marker_N(id);
    m[i].confidence = 1.0;
    m[i].rejection = MarkerRejection::kNone;
  }
  return m;
}

Pose random_pose(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Pose X = Pose::Identity();
  X.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
  X.translation() = Vector3(0.02 * u(rng), 0.02 * u(rng), 0.08 + 0.02 * u(rng));
  return X;
}

}  // namespace

TEST_CASE("needle model geometry follows the documented frame N", "[vision][needle_model]") {
  const NeedleModel model;
  const double r = model.radius_m();
  CHECK(r == Approx(0.026 / std::numbers::pi));
  // Tip on -y, arc midpoint on +x, tail on +y (the simulator's convention); all in z = 0.
  CHECK((model.point_N(0.0) - Vector3(0.0, -r, 0.0)).norm() < 1e-12);
  CHECK((model.point_N(0.5) - Vector3(r, 0.0, 0.0)).norm() < 1e-12);
  CHECK((model.point_N(1.0) - Vector3(0.0, r, 0.0)).norm() < 1e-12);
  // Arc length by summation, tangent = normalised derivative.
  double length = 0.0;
  for (int i = 0; i < 1000; ++i) {
    length += (model.point_N((i + 1) / 1000.0) - model.point_N(i / 1000.0)).norm();
    const double s = (i + 0.5) / 1000.0;
    const Vector3 d = (model.point_N(s + 1e-6) - model.point_N(s - 1e-6)).normalized();
    if (i % 100 == 0) CHECK((d - model.tangent_N(s)).norm() < 1e-6);
  }
  CHECK(length == Approx(0.026).epsilon(1e-5));
  // Marker centroids sit just inside the arc, at their arc fractions.
  for (MarkerId id : kAllMarkers) {
    const Vector3 on_arc = model.point_N(model.config().marker_arc_fractions[index_of(id)]);
    CHECK((model.marker_N(id) - on_arc).norm() < 1e-4);
    CHECK(model.marker_N(id).norm() < r);
  }
  // The three distances differ enough to identify tip and tail.
  const double d_tm = model.marker_distance_m(MarkerId::kTip, MarkerId::kMiddle);
  const double d_mt = model.marker_distance_m(MarkerId::kMiddle, MarkerId::kTail);
  CHECK(std::abs(d_tm - d_mt) > 0.002);
  // Helpers in E.
  std::mt19937 rng(2);
  const Pose X_EN = random_pose(rng);
  const NeedlePlane plane = needle_plane(X_EN);
  CHECK(std::abs(plane.signed_distance_m(needle_grasp_point(X_EN, model))) < 1e-12);
  CHECK((needle_grasp_point(X_EN, model) - X_EN * model.point_N(2.0 / 3.0)).norm() < 1e-12);
  CHECK(std::abs(needle_tangent(X_EN, model, 0.3).dot(plane.n_E)) < 1e-12);
}

TEST_CASE("needle models whose markers cannot be told apart are rejected",
          "[vision][needle_model]") {
  NeedleModelConfig symmetric;
  symmetric.marker_arc_fractions = {0.15, 0.5, 0.85};
  CHECK_THROWS_AS(NeedleModel(symmetric), std::invalid_argument);
  NeedleModelConfig overlapping;
  overlapping.marker_arc_fractions = {0.10, 0.12, 0.85};
  CHECK_THROWS_AS(NeedleModel(overlapping), std::invalid_argument);
  NeedleModelConfig off_wire;
  off_wire.marker_arc_fractions = {0.0, 0.4, 0.85};
  CHECK_THROWS_AS(NeedleModel(off_wire), std::invalid_argument);
}

TEST_CASE("three exact markers give the exact pose", "[vision][needle_estimator][property]") {
  const NeedleModel model;
  const NeedleEstimator estimator(model);
  const int seed = GENERATE(range(0, 50));
  std::mt19937 rng(static_cast<std::uint32_t>(seed));
  const Pose X_EN = random_pose(rng);
  std::array<Vector3, 3> p;
  for (MarkerId id : kAllMarkers) p[index_of(id)] = X_EN * model.marker_N(id);
  Pose fit;
  Eigen::Matrix<double, 6, 6> cov;
  const double residual = estimator.fit_three(p, fit, cov);
  CHECK(residual < 1e-12);
  CHECK((fit.matrix() - X_EN.matrix()).norm() < 1e-9);
  // Covariance: symmetric positive definite, floor-limited.
  CHECK((cov - cov.transpose()).norm() < 1e-12 * cov.norm());
  CHECK(cov.ldlt().isPositive());
  CHECK(cov.diagonal().minCoeff() > 0.0);
}

TEST_CASE("estimator: tracked, partial, outliers and smoothing", "[vision][needle_estimator]") {
  const NeedleModel model;
  NeedleEstimator estimator(model);
  std::mt19937 rng(4);
  Pose X_EN = random_pose(rng);
  const Duration dt = from_seconds(0.04);
  Timestamp t{0};

  NeedleEstimate e = estimator.update(markers_at(model, X_EN), t);
  REQUIRE(e.state == NeedleTrackState::kTracked);
  CHECK((e.X_EN.matrix() - X_EN.matrix()).norm() < 1e-9);
  CHECK(e.markers_used == 3);

  SECTION("two markers move the previous pose") {
    X_EN.translation() += Vector3(0.001, -0.0005, 0.0);
    t += dt;
    e = estimator.update(markers_at(model, X_EN, {true, false, true}), t);
    CHECK(e.state == NeedleTrackState::kPartial);
    CHECK(e.markers_used == 2);
    CHECK((e.X_EN_measured.translation() - X_EN.translation()).norm() < 1e-9);
    CHECK(rotation_angle_between(e.X_EN_measured.linear(), X_EN.linear()) < 1e-9);
    CHECK(e.covariance.allFinite());
    CHECK(e.position_std_m > 0.0);
    // One marker shortly after: the predicted pose translated onto it, rotation kept.
    const Pose before = e.X_EN;
    X_EN.translation() += Vector3(0.0005, 0.0, 0.0);
    t += dt;
    e = estimator.update(markers_at(model, X_EN, {false, true, false}), t);
    CHECK(e.state == NeedleTrackState::kPartial);
    CHECK(e.markers_used == 1);
    CHECK((e.X_EN_measured * model.marker_N(MarkerId::kMiddle) -
           X_EN * model.marker_N(MarkerId::kMiddle))
              .norm() < 1e-9);
    CHECK(rotation_angle_between(e.X_EN_measured.linear(), before.linear()) < 1e-6);
    // One marker long after the last frame with two is not enough.
    for (int i = 0; i < 14; ++i) {
      t += dt;
      e = estimator.update(markers_at(model, X_EN, {false, true, false}), t);
    }
    CHECK(e.state == NeedleTrackState::kLost);
    // Two markers long after the last full fit are not trusted.
    t += from_seconds(0.6);
    e = estimator.update(markers_at(model, X_EN, {true, true, false}), t);
    CHECK(e.state == NeedleTrackState::kLost);
  }
  SECTION("a sudden jump is an outlier until it persists") {
    Pose jumped = X_EN;
    jumped.translation() += Vector3(0.02, 0.0, 0.0);
    t += dt;
    e = estimator.update(markers_at(model, jumped), t);
    CHECK(e.outlier);
    CHECK(e.state == NeedleTrackState::kLost);
    CHECK((e.X_EN.translation() - X_EN.translation()).norm() < 1e-6);
    t += dt;
    e = estimator.update(markers_at(model, jumped), t);
    CHECK(e.outlier);
    t += dt;
    e = estimator.update(markers_at(model, jumped), t);
    CHECK_FALSE(e.outlier);
    CHECK(e.state == NeedleTrackState::kTracked);
    CHECK((e.X_EN.translation() - jumped.translation()).norm() < 1e-9);
  }
  SECTION("a fit that does not match the model is rejected") {
    Markers3d m = markers_at(model, X_EN);
    m[1].p_E += Vector3(0.0, 0.0, 0.004);
    t += dt;
    e = estimator.update(m, t);
    CHECK(e.state == NeedleTrackState::kLost);
    CHECK(e.fit_residual_m > 0.0015);
  }
  SECTION("smoothing reduces noise on a still needle") {
    std::normal_distribution<double> noise(0.0, 0.0003);
    double raw_sq = 0.0, filtered_sq = 0.0;
    for (int i = 0; i < 300; ++i) {
      Markers3d m = markers_at(model, X_EN);
      for (Marker3d& x : m) x.p_E += Vector3(noise(rng), noise(rng), noise(rng));
      t += dt;
      e = estimator.update(m, t);
      REQUIRE(e.state == NeedleTrackState::kTracked);
      if (i < 20) continue;
      raw_sq += (e.X_EN_measured.translation() - X_EN.translation()).squaredNorm();
      filtered_sq += (e.X_EN.translation() - X_EN.translation()).squaredNorm();
    }
    CHECK(filtered_sq < 0.8 * raw_sq);
  }
  SECTION("the filter follows constant motion without lag in the long run") {
    const Vector3 v(0.01, 0.0, -0.005);  // m/s
    for (int i = 0; i < 100; ++i) {
      X_EN.translation() += v * 0.04;
      t += dt;
      e = estimator.update(markers_at(model, X_EN), t);
    }
    CHECK((e.X_EN.translation() - X_EN.translation()).norm() < 1e-5);
    CHECK((e.v_E - v).norm() < 1e-3);
  }
}

}  // namespace needlepick

namespace needlepick {

TEST_CASE("estimator: a whole fit after partial frames outranks the prediction",
          "[vision][needle_estimator]") {
  const NeedleModel model;
  NeedleEstimator est(model);
  std::mt19937 rng(17);
  const Pose A = random_pose(rng);
  const Duration dt = from_seconds(0.04);
  Timestamp t{0};
  for (int k = 0; k < 5; ++k) {
    t += dt;
    REQUIRE(est.update(markers_at(model, A), t).state == NeedleTrackState::kTracked);
  }
  // While tracked, a three-marker fit 8 mm away is an outlier (a wrong identity would look so).
  Pose B = A;
  B.translation() += Vector3(0.008, 0.0, 0.0);
  t += dt;
  NeedleEstimate e = est.update(markers_at(model, B), t);
  CHECK(e.outlier);
  CHECK(e.state == NeedleTrackState::kLost);
  // Back to A, then two partial frames (the tail hidden)...
  for (int k = 0; k < 2; ++k) {
    t += dt;
    REQUIRE(est.update(markers_at(model, A), t).state == NeedleTrackState::kTracked);
  }
  for (int k = 0; k < 2; ++k) {
    t += dt;
    REQUIRE(est.update(markers_at(model, A, {true, true, false}), t).state ==
            NeedleTrackState::kPartial);
  }
  // ... after which the whole fit is believed at once: the needle moved while partly hidden.
  t += dt;
  e = est.update(markers_at(model, B), t);
  CHECK_FALSE(e.outlier);
  REQUIRE(e.state == NeedleTrackState::kTracked);
  CHECK((e.X_EN.translation() - B.translation()).norm() < 1e-9);
}

TEST_CASE("estimator: the rotation walk sets how fast an unseen rotation's prior widens",
          "[vision][needle_estimator]") {
  // Two markers say nothing about the rotation about their chord: its variance grows by the
  // configured random walk each frame, and a static needle's estimate stays where it was.
  const NeedleModel model;
  std::mt19937 rng(11);
  const Pose X_EN = random_pose(rng);
  const Vector3 chord_N =
      (model.marker_N(MarkerId::kTail) - model.marker_N(MarkerId::kTip)).normalized();
  auto chord_variance = [&](const NeedleEstimate& e) {
    return chord_N.dot(e.covariance.bottomRightCorner<3, 3>() * chord_N);
  };
  auto run = [&](double walk_rad_per_sqrt_s, std::vector<double>& variances) {
    NeedleEstimatorConfig c;
    c.rotation_walk_rad_per_sqrt_s = walk_rad_per_sqrt_s;
    NeedleEstimator estimator(model, c);
    Timestamp t{0};
    NeedleEstimate e = estimator.update(markers_at(model, X_EN), t);
    REQUIRE(e.state == NeedleTrackState::kTracked);
    variances = {chord_variance(e)};
    for (int i = 0; i < 10; ++i) {
      t += from_seconds(0.04);
      e = estimator.update(markers_at(model, X_EN, {true, false, true}), t);
      REQUIRE(e.state == NeedleTrackState::kPartial);
      variances.push_back(chord_variance(e));
      CHECK(rotation_angle_between(e.X_EN.linear(), X_EN.linear()) < 1e-6);
    }
  };
  std::vector<double> slow, fast;
  run(0.1, slow);
  run(0.5, fast);
  for (std::size_t i = 1; i < slow.size(); ++i) {
    CHECK(slow[i] > slow[i - 1]);
    CHECK(fast[i] > fast[i - 1]);
  }
  // Per frame 0.1²·0.04 + 1e-4 against 0.5²·0.04 + 1e-4 (the per-measurement floor): the
  // faster walk widens the prior several times more.
  const double slow_growth = slow.back() - slow.front();
  const double fast_growth = fast.back() - fast.front();
  CHECK(slow_growth > 0.5 * 10 * (0.01 * 0.04 + 1e-4));
  CHECK(fast_growth > 5.0 * slow_growth);
  NeedleEstimatorConfig bad;
  bad.rotation_walk_rad_per_sqrt_s = 0.0;
  CHECK_THROWS_WITH(NeedleEstimator(model, bad), Catch::Contains("rotation_walk_rad_per_sqrt_s"));
}

TEST_CASE("estimator: a failed image fit falls back to the triangulated markers",
          "[vision][needle_estimator]") {
  // An observation that gives the image fit nothing to fit (no band found in either eye) must
  // not lose a frame whose markers were triangulated.
  const NeedleModel model;
  const StereoRig rig = test::load_test_rig();
  NeedleEstimator estimator(model, rig);
  std::mt19937 rng(5);
  Pose X_EN = random_pose(rng);
  Timestamp t{0};
  const StereoObservation empty;
  REQUIRE(estimator.update(markers_at(model, X_EN), t, &empty).state == NeedleTrackState::kTracked);
  t += from_seconds(0.04);
  X_EN.translation() += Vector3(0.0003, 0.0, 0.0);
  const NeedleEstimate e =
      estimator.update(markers_at(model, X_EN, {true, false, true}), t, &empty);
  CHECK(e.state == NeedleTrackState::kPartial);
  CHECK_FALSE(e.outlier);
  CHECK((e.X_EN_measured * model.marker_N(MarkerId::kTip) - X_EN * model.marker_N(MarkerId::kTip))
            .norm() < 1e-6);
}

}  // namespace needlepick
