#include <catch2/catch.hpp>
#include <cmath>
#include <random>

#include "synthetic_scene.h"
#include "vision/triangulator.h"

namespace needlepick {
namespace {

/// A random point in front of the rig that both eyes see, at least 10 px inside each image.
Vector3 random_visible_point(const StereoRig& rig, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(10.0, 630.0), v(10.0, 470.0), z(0.04, 0.20);
  const cv::Matx33d Kinv = rig.K1().inv();
  for (;;) {
    const double depth = z(rng);
    const cv::Vec3d ray = Kinv * cv::Vec3d(u(rng), v(rng), 1.0);
    const Vector3 p(ray[0] * depth, ray[1] * depth, depth);
    const cv::Point2d l = rig.project(Eye::kLeft, p);
    const cv::Point2d r = rig.project(Eye::kRight, p);
    const cv::Rect2d inside(10, 10, 620, 460);
    if (inside.contains(l) && inside.contains(r)) return p;
  }
}

StereoObservation observe(const StereoRig& rig, const std::array<Vector3, 3>& p_E) {
  StereoObservation obs;
  for (std::size_t i = 0; i < 3; ++i) {
    auto& m = obs.markers[i];
    m.left.found = m.right.found = m.stereo = true;
    m.left.p_px = rig.project(Eye::kLeft, p_E[i]);
    m.right.p_px = rig.project(Eye::kRight, p_E[i]);
    m.confidence = 1.0;
  }
  obs.stereo_count = 3;
  return obs;
}

}  // namespace

TEST_CASE("triangulate(project(p)) == p for points in the field of view",
          "[vision][triangulator][property]") {
  const StereoRig rig = test::load_test_rig();
  const Triangulator tri(rig);
  const int seed = GENERATE(range(0, 200));
  std::mt19937 rng(static_cast<std::uint32_t>(seed));
  const Vector3 p = random_visible_point(rig, rng);
  const TriangulatedPoint t =
      tri.triangulate(rig.project(Eye::kLeft, p), rig.project(Eye::kRight, p));
  INFO("p = " << p.transpose() << ", got " << t.p_E.transpose());
  REQUIRE(t.finite);
  CHECK((t.p_E - p).norm() < 1e-6);
  CHECK(t.reprojection_error_px < 1e-6);
  CHECK(t.depth_left_m == Approx(p.z()).margin(1e-6));
  CHECK(tri.passes_geometry(t));
}

TEST_CASE("with 0.3 px noise the depth error is what stereo geometry predicts",
          "[vision][triangulator][property]") {
  // For a near-parallel rig the depth error is dZ = Z²/(f·B)·d(disparity), and the optimal
  // estimate's disparity noise is sqrt(2)·σ (one x measurement per eye); rows carry none.
  const StereoRig rig = test::load_test_rig();
  const Triangulator tri(rig);
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, 0.3);
  const double f = rig.rectification().P1(0, 0);
  double sum_sq_error = 0.0, sum_sq_predicted = 0.0, sum_sq_lateral = 0.0;
  double sum_sq_lateral_predicted = 0.0;
  const int n = 3000;
  for (int i = 0; i < n; ++i) {
    const Vector3 p = random_visible_point(rig, rng);
    cv::Point2d l = rig.project(Eye::kLeft, p), r = rig.project(Eye::kRight, p);
    l += cv::Point2d(noise(rng), noise(rng));
    r += cv::Point2d(noise(rng), noise(rng));
    const TriangulatedPoint t = tri.triangulate(l, r);
    REQUIRE(t.finite);
    const double sigma_z = p.z() * p.z() / (f * rig.baseline_m()) * std::sqrt(2.0) * 0.3;
    sum_sq_error += (t.p_E.z() - p.z()) * (t.p_E.z() - p.z());
    sum_sq_predicted += sigma_z * sigma_z;
    sum_sq_lateral += (t.p_E.head<2>() - p.head<2>()).squaredNorm();
    // Lateral: X = x·Z/f, so depth error leaks in through the ray's slope, plus the image noise
    // itself scaled to the depth (σ/√2 per axis after averaging the eyes, two axes).
    const double slope_sq = p.head<2>().squaredNorm() / (p.z() * p.z());
    sum_sq_lateral_predicted +=
        slope_sq * sigma_z * sigma_z + (p.z() / f) * (p.z() / f) * 0.3 * 0.3;
  }
  const double ratio = std::sqrt(sum_sq_error / sum_sq_predicted);
  INFO("rms depth error / predicted = " << ratio);
  CHECK(ratio > 0.8);
  CHECK(ratio < 1.25);
  const double lateral_ratio = std::sqrt(sum_sq_lateral / sum_sq_lateral_predicted);
  INFO("rms lateral error / predicted = " << lateral_ratio);
  CHECK(lateral_ratio > 0.8);
  CHECK(lateral_ratio < 1.25);
}

TEST_CASE("triangulation gates reprojection, depth and jumps", "[vision][triangulator]") {
  const StereoRig rig = test::load_test_rig();
  TriangulatorConfig cfg;
  cfg.max_jump_m = 0.01;
  cfg.jump_reset_frames = 3;
  Triangulator tri(rig, cfg);
  std::array<Vector3, 3> p = {Vector3(0.0, 0.0, 0.08), Vector3(0.008, 0.0, 0.08),
                              Vector3(0.0, 0.01, 0.085)};

  SECTION("consistent points are valid") {
    const Markers3d m = tri.triangulate_markers(observe(rig, p), Timestamp{0});
    for (const Marker3d& x : m) {
      CHECK(x.valid);
      CHECK(x.rejection == MarkerRejection::kNone);
      CHECK(x.confidence > 0.9);
    }
  }
  SECTION("vertical mismatch fails the reprojection gate") {
    StereoObservation obs = observe(rig, p);
    obs.markers[1].right.p_px.y += 6.0;
    const Markers3d m = tri.triangulate_markers(obs, Timestamp{0});
    CHECK(m[0].valid);
    CHECK_FALSE(m[1].valid);
    CHECK(m[1].rejection == MarkerRejection::kReprojection);
    CHECK(m[1].p_E.allFinite());
  }
  SECTION("points outside the depth range are rejected") {
    p[2] = Vector3(0.0, 0.0, 0.5);
    const Markers3d m = tri.triangulate_markers(observe(rig, p), Timestamp{0});
    CHECK_FALSE(m[2].valid);
    CHECK(m[2].rejection == MarkerRejection::kDepth);
  }
  SECTION("a jump is rejected until it persists") {
    tri.triangulate_markers(observe(rig, p), Timestamp{0});
    p[0] += Vector3(0.03, 0.0, 0.0);
    const Duration dt = from_seconds(0.04);
    CHECK(tri.triangulate_markers(observe(rig, p), dt)[0].rejection == MarkerRejection::kJump);
    CHECK(tri.triangulate_markers(observe(rig, p), 2 * dt)[0].rejection == MarkerRejection::kJump);
    CHECK(tri.triangulate_markers(observe(rig, p), 3 * dt)[0].valid);
    // An old previous estimate does not gate.
    p[1] += Vector3(0.03, 0.0, 0.0);
    CHECK(tri.triangulate_markers(observe(rig, p), from_seconds(1.0))[1].valid);
  }
  SECTION("unobserved markers are reported as such") {
    StereoObservation obs = observe(rig, p);
    obs.markers[2].stereo = false;
    const Markers3d m = tri.triangulate_markers(obs, Timestamp{0});
    CHECK(m[2].rejection == MarkerRejection::kNotObserved);
    CHECK_FALSE(m[2].valid);
  }
}

TEST_CASE("epipolar distance is zero for true matches and grows with row offset",
          "[vision][triangulator]") {
  const StereoRig rig = test::load_test_rig();
  const Triangulator tri(rig);
  std::mt19937 rng(5);
  for (int i = 0; i < 20; ++i) {
    const Vector3 p = random_visible_point(rig, rng);
    std::vector<cv::Point2d> l, r;
    rig.undistort(Eye::kLeft, {rig.project(Eye::kLeft, p)}, l);
    rig.undistort(Eye::kRight, {rig.project(Eye::kRight, p)}, r);
    CHECK(tri.epipolar_distance_px(l[0], r[0]) < 1e-6);
    CHECK(tri.epipolar_distance_px(l[0], r[0] + cv::Point2d(0.0, 4.0)) ==
          Approx(4.0).epsilon(0.05));
  }
}

}  // namespace needlepick
