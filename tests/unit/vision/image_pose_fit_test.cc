#include <catch2/catch.hpp>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

#include "synthetic_scene.h"
#include "vision/image_pose_fit.h"

namespace needlepick {
namespace {

using Matrix6 = Eigen::Matrix<double, 6, 6>;

/// Random needle pose 70–90 mm in front of the left eye, tilted at most ~60° from facing it.
Pose random_pose(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Pose X = Pose::Identity();
  const Vector3 axis = Vector3(u(rng), u(rng), 0.3 * u(rng)).normalized();
  X.linear() = Eigen::AngleAxisd(1.0 * u(rng), axis).toRotationMatrix() *
               Eigen::AngleAxisd(3.14159 * u(rng), Vector3::UnitZ()).toRotationMatrix();
  X.translation() = Vector3(0.01 * u(rng), 0.01 * u(rng), 0.08 + 0.01 * u(rng));
  return X;
}

Pose perturb(const Pose& X, const Vector3& dp, const Vector3& dtheta) {
  Pose out = X;
  out.translation() += dp;
  const double a = dtheta.norm();
  if (a > 0.0) out.linear() = Eigen::AngleAxisd(a, dtheta / a).toRotationMatrix() * X.linear();
  return out;
}

/// Exact observations of the bands at pose X: centroids, axes and lengths as the tracker would
/// report them for whole bands, for the markers/eyes in `seen` ([marker][eye]).
StereoObservation observe(const StereoRig& rig, const NeedleModel& model, const Pose& X,
                          const std::array<std::array<bool, 2>, kMarkerCount>& seen) {
  StereoObservation obs;
  const double half = 0.5 * model.config().marker_band_length_m / model.config().arc_length_m;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const double s0 = model.config().marker_arc_fractions[m];
    for (int e = 0; e < 2; ++e) {
      if (!seen[m][static_cast<std::size_t>(e)]) continue;
      const Eye eye = e == 0 ? Eye::kLeft : Eye::kRight;
      MarkerObservation& o = e == 0 ? obs.markers[m].left : obs.markers[m].right;
      const cv::Point2d a = rig.project(eye, needle_point(X, model, s0 - half));
      const cv::Point2d b = rig.project(eye, needle_point(X, model, s0 + half));
      o.found = true;
      o.p_px = rig.project(eye, X * model.marker_N(kAllMarkers[m]));
      o.length_px = cv::norm(b - a);
      o.axis = (b - a) / o.length_px;
    }
    obs.markers[m].stereo = seen[m][0] && seen[m][1];
  }
  return obs;
}

double worst_marker_error(const NeedleModel& model, const Pose& a, const Pose& b) {
  double worst = 0.0;
  for (MarkerId id : kAllMarkers) {
    worst = std::max(worst, (a * model.marker_N(id) - b * model.marker_N(id)).norm());
  }
  return worst;
}

Matrix6 loose_prior() {
  Matrix6 P = Matrix6::Zero();
  P.topLeftCorner<3, 3>() = Eigen::Matrix3d::Identity() * std::pow(0.002, 2);
  P.bottomRightCorner<3, 3>() = Eigen::Matrix3d::Identity() * std::pow(0.2, 2);
  return P;
}

}  // namespace

TEST_CASE("image pose fit recovers the pose from one stereo marker and a one-eye marker",
          "[vision][image_pose_fit][property]") {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  const ImagePoseFit fit(rig, model);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 50; ++trial) {
    const Pose truth = random_pose(rng);
    // The prior is off by up to 1 mm and ~6°: what one frame of a moving needle does.
    const Pose prior = perturb(truth, 0.001 * Vector3(u(rng), u(rng), u(rng)).normalized() * u(rng),
                               0.1 * Vector3(u(rng), u(rng), u(rng)).normalized());
    const StereoObservation obs =
        observe(rig, model, truth, {{{true, true}, {false, false}, {false, true}}});
    const ImagePoseFitResult r = fit.fit(obs, prior, loose_prior());
    INFO("trial " << trial);
    REQUIRE(r.ok);
    CHECK(r.observations == 3);
    CHECK(r.used[0][0]);
    CHECK_FALSE(r.used[1][0]);
    // Tip stereo + tail ray + band directions observe every degree of freedom: the fit lands
    // well inside the prior's error (the loose prior still pulls a little along the weakly
    // observed directions, as it should).
    const double prior_error = worst_marker_error(model, prior, truth);
    const double error = worst_marker_error(model, r.X_EN, truth);
    CHECK(error < 0.0007);
    CHECK(error <= std::max(prior_error, 0.0002));
    CHECK(r.rms_across_px < 0.1);
    CHECK(r.covariance.allFinite());
    CHECK((r.X_EN.linear().transpose() * r.X_EN.linear() - Eigen::Matrix3d::Identity()).norm() <
          1e-9);
  }
}

TEST_CASE("image pose fit fixes the rotation about the chord from the band directions",
          "[vision][image_pose_fit][property]") {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  const ImagePoseFit fit(rig, model);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  double sum = 0.0;
  const int trials = 50;
  for (int trial = 0; trial < trials; ++trial) {
    const Pose truth = random_pose(rng);
    // Rotated about the middle–tail chord by ~6°: invisible to the two points alone.
    const Vector3 a = truth * model.marker_N(MarkerId::kMiddle);
    const Vector3 b = truth * model.marker_N(MarkerId::kTail);
    Pose prior = truth;
    const Rotation R(Eigen::AngleAxisd(0.1 * (u(rng) > 0 ? 1 : -1), (b - a).normalized()));
    prior.linear() = R * truth.linear();
    prior.translation() = a + R * (truth.translation() - a);
    const StereoObservation obs =
        observe(rig, model, truth, {{{false, false}, {true, true}, {true, true}}});
    const ImagePoseFitResult r = fit.fit(obs, prior, loose_prior());
    REQUIRE(r.ok);
    // The prior alone is wrong by a millimetre or more at the hidden tip; the directions of the
    // two visible bands take most of that out where they see the rotation (when it mostly tilts
    // the bands in depth they see little of it, and the fit never does worse than the prior).
    const double prior_error = worst_marker_error(model, prior, truth);
    CHECK(prior_error > 0.0008);
    const double error = worst_marker_error(model, r.X_EN, truth);
    CHECK(error <= prior_error);
    sum += error / prior_error;
  }
  INFO("mean remaining fraction " << sum / trials);
  CHECK(sum / trials < 0.45);  // points alone would leave 1.0
}

TEST_CASE("image pose fit down-weights a band partly hidden along its length",
          "[vision][image_pose_fit]") {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  const ImagePoseFit fit(rig, model);
  std::mt19937 rng(3);
  for (int trial = 0; trial < 20; ++trial) {
    const Pose truth = random_pose(rng);
    StereoObservation obs =
        observe(rig, model, truth, {{{true, true}, {false, false}, {true, true}}});
    // The right eye sees only 60 % of the tip band: centroid 20 % of the length off along it.
    MarkerObservation& cut = obs.markers[0].right;
    cut.p_px += 0.2 * cut.length_px * cut.axis;
    cut.length_px *= 0.6;
    const ImagePoseFitResult r = fit.fit(obs, truth, loose_prior());
    REQUIRE(r.ok);
    // Triangulating the displaced centroid would put the tip millimetres off; the fit stays
    // within a fraction of one.
    CHECK(worst_marker_error(model, r.X_EN, truth) < 0.0005);
  }
}

TEST_CASE("image pose fit drops an observation that contradicts the others",
          "[vision][image_pose_fit]") {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  const ImagePoseFit fit(rig, model);
  std::mt19937 rng(5);
  const Pose truth = random_pose(rng);
  StereoObservation obs = observe(rig, model, truth, {{{true, true}, {true, true}, {true, false}}});
  // The tail's one-eye "detection" is the instrument's reflection 25 px across the band.
  MarkerObservation& wrong = obs.markers[2].left;
  wrong.p_px += 25.0 * cv::Point2d(-wrong.axis.y, wrong.axis.x);
  // A one-frame prior (0.5 mm, ~3°), as the estimator gives it.
  Matrix6 prior = Matrix6::Zero();
  prior.topLeftCorner<3, 3>() = Eigen::Matrix3d::Identity() * std::pow(0.0005, 2);
  prior.bottomRightCorner<3, 3>() = Eigen::Matrix3d::Identity() * std::pow(0.05, 2);
  const ImagePoseFitResult r = fit.fit(obs, truth, prior);
  REQUIRE(r.ok);
  CHECK_FALSE(r.used[2][0]);
  CHECK(r.observations == 4);
  CHECK(worst_marker_error(model, r.X_EN, truth) < 0.0003);
}

TEST_CASE("image pose fit refuses no observations, a singular prior and NaN input",
          "[vision][image_pose_fit]") {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  const ImagePoseFit fit(rig, model);
  std::mt19937 rng(9);
  const Pose truth = random_pose(rng);
  CHECK_FALSE(fit.fit(StereoObservation{}, truth, loose_prior()).ok);
  const StereoObservation obs =
      observe(rig, model, truth, {{{true, true}, {false, false}, {false, false}}});
  CHECK_FALSE(fit.fit(obs, truth, Matrix6::Zero()).ok);
  Pose nan_pose = truth;
  nan_pose.translation().x() = std::nan("");
  CHECK_FALSE(fit.fit(obs, nan_pose, loose_prior()).ok);
  StereoObservation nan_obs = obs;
  nan_obs.markers[0].left.p_px.x = std::nan("");
  const ImagePoseFitResult r = fit.fit(nan_obs, truth, loose_prior());
  REQUIRE(r.ok);  // the right eye is still there
  CHECK_FALSE(r.used[0][0]);
  CHECK(r.X_EN.matrix().allFinite());
  ImagePoseFitConfig bad;
  bad.iterations = 0;
  CHECK_THROWS_WITH(ImagePoseFit(rig, model, bad), Catch::Contains("iterations"));
}

}  // namespace needlepick

namespace needlepick {
namespace {

/// A dark pair with the whole wire drawn bright (no bands: the observations are given).
void draw_wire(const StereoRig& rig, const NeedleModel& model, const Pose& X, cv::Mat& left,
               cv::Mat& right) {
  for (int e = 0; e < 2; ++e) {
    const Eye eye = e == 0 ? Eye::kLeft : Eye::kRight;
    cv::Mat& image = e == 0 ? left : right;
    image = cv::Mat(rig.image_size(), CV_8UC3, cv::Scalar(40, 40, 60));
    std::vector<cv::Point3d> p_E;
    for (int k = 0; k <= 400; ++k) {
      const Vector3 p = needle_point(X, model, k / 400.0);
      p_E.emplace_back(p.x(), p.y(), p.z());
    }
    std::vector<cv::Point2d> px;
    rig.project(eye, p_E, px);
    std::vector<cv::Point> pts;
    for (const cv::Point2d& q : px) pts.emplace_back(cv::Point(q * 16.0 + cv::Point2d(8, 8)));
    const double width = rig.K(eye)(0, 0) * model.config().wire_diameter_m / X.translation().z();
    cv::polylines(image, pts, false, cv::Scalar(225, 228, 230),
                  static_cast<int>(std::lround(width)), cv::LINE_AA, 4);
  }
}

}  // namespace

TEST_CASE("image pose fit uses the bare wire to fix the rotation about a lone visible band",
          "[vision][image_pose_fit]") {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  const ImagePoseFit fit(rig, model);
  std::mt19937 rng(21);
  double with_sum = 0.0, without_sum = 0.0;
  std::size_t wire_points = 0;
  const int trials = 20;
  for (int trial = 0; trial < trials; ++trial) {
    const Pose truth = random_pose(rng);
    // The prior is rolled by ~6° about the tail band's tangent: the tail alone cannot see it.
    const double s_tail = model.config().marker_arc_fractions[2];
    const Vector3 at = truth * model.marker_N(MarkerId::kTail);
    const Vector3 axis = needle_tangent(truth, model, s_tail);
    const Rotation R(Eigen::AngleAxisd(trial % 2 == 0 ? 0.1 : -0.1, axis));
    Pose prior = truth;
    prior.linear() = R * truth.linear();
    prior.translation() = at + R * (truth.translation() - at);
    const StereoObservation obs =
        observe(rig, model, truth, {{{false, false}, {false, false}, {true, true}}});
    cv::Mat left, right;
    draw_wire(rig, model, truth, left, right);
    const ImagePoseFitResult with = fit.fit(obs, prior, loose_prior(), &left, &right);
    const ImagePoseFitResult without = fit.fit(obs, prior, loose_prior());
    REQUIRE(with.ok);
    REQUIRE(without.ok);
    CHECK(without.wire_points == 0);
    wire_points += with.wire_points;
    with_sum += worst_marker_error(model, with.X_EN, truth);
    without_sum += worst_marker_error(model, without.X_EN, truth);
  }
  INFO("mean worst marker error with the wire " << with_sum / trials * 1e3 << " mm, without "
                                                << without_sum / trials * 1e3 << " mm");
  CHECK(wire_points > 10u * trials);
  CHECK(with_sum / trials < 0.0005);
  CHECK(with_sum < 0.5 * without_sum);
  // Images of the wrong size are ignored rather than read out of bounds.
  cv::Mat small(100, 100, CV_8UC3, cv::Scalar::all(255));
  const Pose truth = random_pose(rng);
  const StereoObservation obs =
      observe(rig, model, truth, {{{true, true}, {false, false}, {true, true}}});
  const ImagePoseFitResult r = fit.fit(obs, truth, loose_prior(), &small, &small);
  REQUIRE(r.ok);
  CHECK(r.wire_points == 0);
}

}  // namespace needlepick
