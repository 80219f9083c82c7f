#include <catch2/catch.hpp>
#include <cmath>
#include <functional>
#include <opencv2/imgproc.hpp>

#include "synthetic_scene.h"
#include "vision/perception.h"

namespace needlepick {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;
const Duration kFramePeriod = from_seconds(0.04);

void check_finite(const PerceptionOutput& out) {
  for (const auto& m : out.observation.markers) {
    CHECK(std::isfinite(m.left.p_px.x));
    CHECK(std::isfinite(m.left.p_px.y));
    CHECK(std::isfinite(m.right.p_px.x));
    CHECK(std::isfinite(m.right.p_px.y));
    CHECK(std::isfinite(m.confidence));
    CHECK(std::isfinite(m.epipolar_error_px));
  }
  for (const auto& m : out.markers_E) {
    CHECK(m.p_E.allFinite());
    CHECK(std::isfinite(m.reprojection_error_px));
    CHECK(std::isfinite(m.confidence));
  }
  CHECK(out.needle.X_EN.matrix().allFinite());
  CHECK(out.needle.X_EN_measured.matrix().allFinite());
  CHECK(out.needle.covariance.allFinite());
  CHECK(std::isfinite(out.needle.position_std_m));
  CHECK(std::isfinite(out.needle.normal_std_rad));
  CHECK(out.needle.v_E.allFinite());
  CHECK(out.needle.w_E.allFinite());
}

/// Checks that each observed marker is the right one: within `tol_px` of the projection of its
/// true 3D centroid, in both eyes, and its 3D position within `tol_m`.
/// Marker centroids are accurate to ~0.08 px rms on these images, i.e. ~0.25 mm rms in depth at
/// 90 mm (Z²/(f·B) = 2.9 mm per pixel of disparity); single markers reach ~0.6 mm.
void check_identities(const StereoRig& rig, const NeedleModel& model, const Pose& X_EN,
                      const PerceptionOutput& out, double tol_px = 1.0, double tol_m = 0.0008) {
  for (MarkerId id : kAllMarkers) {
    const auto& o = out.observation.markers[index_of(id)];
    const Vector3 truth = X_EN * model.marker_N(id);
    INFO("marker " << marker_name(id));
    if (o.left.found) CHECK(cv::norm(o.left.p_px - rig.project(Eye::kLeft, truth)) < tol_px);
    if (o.right.found) CHECK(cv::norm(o.right.p_px - rig.project(Eye::kRight, truth)) < tol_px);
    const Marker3d& m = out.markers_E[index_of(id)];
    if (m.valid) CHECK((m.p_E - truth).norm() < tol_m);
  }
}

double normal_error_rad(const Pose& truth, const Pose& estimate) {
  return std::acos(std::clamp(estimate.linear().col(2).dot(truth.linear().col(2)), -1.0, 1.0));
}

/// Per-frame bounds; the 3° goal (docs/tracking.md) is checked on the mean over a set of poses,
/// because a single frame's normal rests on one marker's depth over a 6.5 mm lever.
void check_pose(const Pose& truth, const NeedleEstimate& est, double tol_m = 0.0005,
                double tol_rad = 10.0 * kDeg) {
  const double position_error = (est.X_EN.translation() - truth.translation()).norm();
  const double normal_error = normal_error_rad(truth, est.X_EN);
  INFO("position error " << position_error * 1e3 << " mm, normal error " << normal_error / kDeg
                         << " deg");
  CHECK(position_error < tol_m);
  CHECK(normal_error < tol_rad);
  CHECK(rotation_angle_between(est.X_EN.linear(), truth.linear()) < 2.0 * tol_rad);
}

struct Fixture {
  StereoRig rig = test::load_test_rig();
  NeedleModel model;
  Perception perception;
  std::uint64_t seq = 0;

  explicit Fixture(const VisionConfig& config = {}) : perception(test::load_test_rig(), config) {}

  /// `cover`: paints over part of the right image after rendering (a one-eye occluder).
  PerceptionOutput step(const Pose& X_EN, const test::SceneOptions& options = {},
                        const std::function<void(cv::Mat&)>& cover = {}) {
    cv::Mat left, right;
    test::render_scene(rig, model, X_EN, options, left, right);
    if (cover) cover(right);
    const Timestamp stamp = kFramePeriod * static_cast<std::int64_t>(seq);
    auto out = perception.step(test::make_frame(left, right, seq++, stamp), stamp);
    REQUIRE(out.is_ok());
    check_finite(out.value());
    return out.value();
  }
};

}  // namespace

TEST_CASE("three markers are identified and the pose recovered under in-plane rotation",
          "[vision][perception]") {
  double normal_sum = 0.0, position_sum = 0.0;
  int n = 0;
  for (double spin_deg = 0.0; spin_deg < 360.0; spin_deg += 30.0) {
    Fixture f;
    const Pose X_EN = test::needle_pose(Vector3(0.003, -0.002, 0.08), 0.15, -0.1, spin_deg * kDeg);
    test::SceneOptions options;
    options.seed = static_cast<std::uint32_t>(spin_deg) + 1;
    const PerceptionOutput out = f.step(X_EN, options);
    INFO("spin " << spin_deg << " deg");
    REQUIRE(out.needle.state == NeedleTrackState::kTracked);
    CHECK(out.observation.stereo_count == 3);
    CHECK(out.observation.mode == TrackerMode::kFullSearch);
    check_identities(f.rig, f.model, X_EN, out);
    check_pose(X_EN, out.needle);
    CHECK(out.needle.position_std_m > 0.0);
    CHECK(out.needle.normal_std_rad > 0.0);
    normal_sum += normal_error_rad(X_EN, out.needle.X_EN);
    position_sum += (out.needle.X_EN.translation() - X_EN.translation()).norm();
    ++n;
  }
  INFO("mean normal error " << normal_sum / n / kDeg << " deg");
  CHECK(normal_sum / n < 3.0 * kDeg);
  CHECK(position_sum / n < 0.0003);
}

TEST_CASE("identities and pose hold under out-of-plane rotation", "[vision][perception]") {
  double normal_sum = 0.0;
  int n = 0;
  for (double tilt_x : {-50.0, -25.0, 0.0, 25.0, 50.0}) {
    for (double tilt_y : {-50.0, 0.0, 50.0}) {
      Fixture f;
      const Pose X_EN =
          test::needle_pose(Vector3(-0.004, 0.003, 0.09), tilt_x * kDeg, tilt_y * kDeg, 1.1);
      test::SceneOptions options;
      options.seed = static_cast<std::uint32_t>(n + 50);
      const PerceptionOutput out = f.step(X_EN, options);
      INFO("tilt " << tilt_x << ", " << tilt_y << " deg");
      REQUIRE(out.needle.state == NeedleTrackState::kTracked);
      check_identities(f.rig, f.model, X_EN, out);
      check_pose(X_EN, out.needle);
      normal_sum += normal_error_rad(X_EN, out.needle.X_EN);
      ++n;
    }
  }
  INFO("mean normal error " << normal_sum / n / kDeg << " deg");
  CHECK(normal_sum / n < 3.0 * kDeg);
}

TEST_CASE("an empty scene gives no needle", "[vision][perception]") {
  Fixture f;
  for (int i = 0; i < 5; ++i) {
    test::SceneOptions options;
    options.needle = false;
    options.distractors = true;
    options.seed = static_cast<std::uint32_t>(10 + i);
    const PerceptionOutput out = f.step(Pose::Identity(), options);
    CHECK(out.needle.state == NeedleTrackState::kLost);
    CHECK(out.observation.stereo_count == 0);
    CHECK(out.observation.candidates_left == 0);
    for (const Marker3d& m : out.markers_E) CHECK_FALSE(m.valid);
  }
}

TEST_CASE("one occluded marker gives a partial estimate with the other two right",
          "[vision][perception]") {
  const int hidden = GENERATE(0, 1, 2);
  Fixture f;
  Pose X_EN = test::needle_pose(Vector3(0.0, 0.0, 0.085), 0.2, 0.1, 0.4);
  REQUIRE(f.step(X_EN).needle.state == NeedleTrackState::kTracked);

  test::SceneOptions occluded;
  occluded.occluded[static_cast<std::size_t>(hidden)] = true;
  for (int i = 0; i < 6; ++i) {
    X_EN.translation() += Vector3(0.0003, 0.0, 0.0);  // slow drift while occluded
    const PerceptionOutput out = f.step(X_EN, occluded);
    INFO("frame " << i << ", hidden "
                  << marker_name(kAllMarkers[static_cast<std::size_t>(hidden)]));
    CHECK(out.needle.state == NeedleTrackState::kPartial);
    CHECK(out.observation.stereo_count == 2);
    CHECK_FALSE(out.markers_E[static_cast<std::size_t>(hidden)].valid);
    check_identities(f.rig, f.model, X_EN, out);
    check_pose(X_EN, out.needle, 0.001, 10.0 * kDeg);
  }
  // The marker reappears: fully tracked again within two frames.
  int recovered_after = -1;
  for (int i = 0; i < 2 && recovered_after < 0; ++i) {
    const PerceptionOutput out = f.step(X_EN);
    check_identities(f.rig, f.model, X_EN, out);
    if (out.needle.state == NeedleTrackState::kTracked) recovered_after = i + 1;
  }
  CHECK(recovered_after >= 1);
}

TEST_CASE("a fresh tracker refuses to guess identities from two markers", "[vision][perception]") {
  Fixture f;
  test::SceneOptions occluded;
  occluded.occluded[0] = true;
  const PerceptionOutput out =
      f.step(test::needle_pose(Vector3(0.0, 0.0, 0.08), 0.0, 0.0, 0.3), occluded);
  CHECK(out.needle.state == NeedleTrackState::kLost);
  CHECK(out.observation.stereo_count == 0);
}

TEST_CASE("a moving needle is tracked in windows with stable identities", "[vision][perception]") {
  Fixture f;
  int tracking_frames = 0;
  const int frames = 40;
  for (int i = 0; i < frames; ++i) {
    const double t = 0.04 * i;
    const Pose X_EN = test::needle_pose(
        Vector3(0.01 * std::sin(1.5 * t), 0.006 * std::cos(2.0 * t) - 0.006, 0.08 + 0.01 * t),
        0.3 * std::sin(t), -0.2 + 0.15 * t, 0.5 + 0.8 * t);
    test::SceneOptions options;
    options.seed = static_cast<std::uint32_t>(100 + i);
    const PerceptionOutput out = f.step(X_EN, options);
    INFO("frame " << i);
    REQUIRE(out.needle.state == NeedleTrackState::kTracked);
    check_identities(f.rig, f.model, X_EN, out);
    // The filter lags a moving target a little; measured pose must be within the spec.
    NeedleEstimate measured = out.needle;
    measured.X_EN = out.needle.X_EN_measured;
    check_pose(X_EN, measured);
    check_pose(X_EN, out.needle, 0.0015, 10.0 * kDeg);
    if (out.observation.mode == TrackerMode::kTracking) ++tracking_frames;
  }
  CHECK(tracking_frames >= frames - 2);  // only the first frame needs a full search
}

TEST_CASE("manual ROI initialisation starts tracking from user boxes", "[vision][perception]") {
  VisionConfig config;
  config.tracker.initialisation = "manual";
  Fixture f(config);
  const Pose X_EN = test::needle_pose(Vector3(0.002, 0.0, 0.08), 0.1, 0.2, 2.0);
  // Nothing happens before the ROIs are given.
  CHECK(f.step(X_EN).observation.mode == TrackerMode::kIdle);

  std::array<cv::Rect, kMarkerCount> left, right;
  for (MarkerId id : kAllMarkers) {
    const Vector3 p = X_EN * f.model.marker_N(id);
    const cv::Point2d l = f.rig.project(Eye::kLeft, p), r = f.rig.project(Eye::kRight, p);
    left[index_of(id)] = cv::Rect(static_cast<int>(l.x) - 12, static_cast<int>(l.y) - 10, 24, 22);
    right[index_of(id)] = cv::Rect(static_cast<int>(r.x) - 11, static_cast<int>(r.y) - 12, 22, 24);
  }
  f.perception.initialise_from_rois(left, right);
  PerceptionOutput out = f.step(X_EN);
  CHECK(out.needle.state == NeedleTrackState::kTracked);
  check_identities(f.rig, f.model, X_EN, out);
  Pose moved = X_EN;
  moved.translation() += Vector3(0.0005, -0.0003, 0.0);
  out = f.step(moved);
  CHECK(out.observation.mode == TrackerMode::kTracking);
  CHECK(out.needle.state == NeedleTrackState::kTracked);
  check_identities(f.rig, f.model, moved, out);
}

TEST_CASE("latency is measured from capture on the pipeline clock", "[vision][perception]") {
  Fixture f;
  cv::Mat left, right;
  test::render_scene(f.rig, f.model, test::needle_pose(Vector3(0, 0, 0.08), 0, 0, 0), {}, left,
                     right);
  SimulatedClock clock(from_seconds(10.0));
  const StereoFrame frame = test::make_frame(left, right, 7, from_seconds(9.995));
  const auto out = f.perception.step(frame, clock);
  REQUIRE(out.is_ok());
  CHECK(out->seq == 7);
  CHECK(out->latency == from_seconds(10.0) - from_seconds(9.995));
}

TEST_CASE("frames that do not match the calibration are refused without throwing",
          "[vision][perception]") {
  Fixture f;
  const cv::Mat small(240, 320, CV_8UC3, cv::Scalar(0, 0, 0));
  const auto out = f.perception.step(test::make_frame(small, small, 0, Timestamp{0}), Timestamp{0});
  REQUIRE_FALSE(out.is_ok());
  CHECK(out.status().code() == StatusCode::kInvalidArgument);
}

TEST_CASE("a band partly hidden in one eye is not triangulated and the pose holds",
          "[vision][perception]") {
  Fixture f;
  const Pose X_EN = test::needle_pose(Vector3(0.002, -0.001, 0.085), 0.2, -0.15, 0.7);
  // A fresh noise seed per frame: identical frames are refused as a frozen camera.
  test::SceneOptions options;
  for (int k = 0; k < 4; ++k) {
    options.seed = static_cast<std::uint32_t>(k + 1);
    const PerceptionOutput out = f.step(X_EN, options);
    REQUIRE(out.needle.state == NeedleTrackState::kTracked);
  }
  // The instrument's edge covers the outer half of the middle band in the right eye only: its
  // centroid there moves along the band by a quarter of the band, which triangulated would put
  // the middle marker millimetres off in depth.
  const double s0 = f.model.config().marker_arc_fractions[1];
  const double half = 0.5 * f.model.config().marker_band_length_m / f.model.config().arc_length_m;
  const cv::Point2d end = f.rig.project(Eye::kRight, needle_point(X_EN, f.model, s0 + half));
  const cv::Point2d mid = f.rig.project(Eye::kRight, needle_point(X_EN, f.model, s0));
  const double radius = cv::norm(end - mid) + 2.0;
  const auto cover = [&](cv::Mat& right) {
    cv::circle(right, cv::Point(end + (end - mid) * (radius / cv::norm(end - mid) - 1.0)),
               static_cast<int>(std::lround(radius)), cv::Scalar(100, 104, 108), cv::FILLED,
               cv::LINE_AA);
  };
  for (int k = 0; k < 3; ++k) {
    options.seed = static_cast<std::uint32_t>(k + 10);
    const PerceptionOutput out = f.step(X_EN, options, cover);
    const auto& middle = out.observation.markers[1];
    INFO("frame " << k << ": right length " << middle.right.length_px << " px, left "
                  << middle.left.length_px << " px");
    REQUIRE(middle.left.found);
    REQUIRE(middle.right.found);
    CHECK(middle.right.truncated);
    CHECK_FALSE(middle.stereo);
    CHECK_FALSE(out.markers_E[1].valid);
    REQUIRE(out.needle.state != NeedleTrackState::kLost);
    for (MarkerId id : kAllMarkers) {
      const Vector3 truth = X_EN * f.model.marker_N(id);
      CHECK((out.needle.X_EN * f.model.marker_N(id) - truth).norm() < 0.0008);
    }
  }
}

TEST_CASE("two hidden markers: the lone band, its direction and the wire carry the pose",
          "[vision][perception]") {
  Fixture f;
  Pose X_EN = test::needle_pose(Vector3(-0.002, 0.002, 0.085), 0.25, 0.1, 2.0);
  test::SceneOptions clear;
  for (int k = 0; k < 4; ++k) {
    clear.seed = static_cast<std::uint32_t>(k + 1);
    REQUIRE(f.step(X_EN, clear).needle.state == NeedleTrackState::kTracked);
  }
  test::SceneOptions hidden;
  hidden.occluded = {true, true, false};
  // 0.6 s with only the tail in view, the needle drifting 2 mm sideways meanwhile.
  for (int k = 0; k < 15; ++k) {
    X_EN.translation() += Vector3(0.00013, 0.0, 0.0);
    hidden.seed = static_cast<std::uint32_t>(k + 10);
    const PerceptionOutput out = f.step(X_EN, hidden);
    INFO("frame " << k);
    CHECK_FALSE(out.markers_E[0].valid);
    CHECK_FALSE(out.markers_E[1].valid);
    REQUIRE(out.needle.state == NeedleTrackState::kPartial);
    for (MarkerId id : kAllMarkers) {
      INFO("marker " << marker_name(id));
      const Vector3 truth = X_EN * f.model.marker_N(id);
      CHECK((out.needle.X_EN * f.model.marker_N(id) - truth).norm() < 0.002);
    }
  }
}

TEST_CASE("a lone marker is named by its recent position after the tracks were lost",
          "[vision][perception]") {
  Fixture f;
  const Pose X_EN = test::needle_pose(Vector3(0.001, 0.001, 0.09), -0.2, 0.1, 0.4);
  test::SceneOptions options;
  for (int k = 0; k < 4; ++k) {
    options.seed = static_cast<std::uint32_t>(k + 1);
    REQUIRE(f.step(X_EN, options).needle.state == NeedleTrackState::kTracked);
  }
  // The needle vanishes long enough for every track to die...
  options.needle = false;
  for (int k = 0; k < 4; ++k) {
    options.seed = static_cast<std::uint32_t>(k + 10);
    CHECK(f.step(X_EN, options).observation.stereo_count == 0);
  }
  // ... and comes back with tip and middle under the instrument: the whole-image search names
  // the tail from where it was a moment ago (a fresh tracker would not, see above).
  options.needle = true;
  options.occluded = {true, true, false};
  options.seed = 20;
  const PerceptionOutput out = f.step(X_EN, options);
  CHECK(out.observation.mode == TrackerMode::kFullSearch);
  REQUIRE(out.observation.markers[2].stereo);
  CHECK_FALSE(out.observation.markers[0].stereo);
  CHECK_FALSE(out.observation.markers[1].stereo);
  // One marker's depth rests on its own disparity alone: ~0.6–0.9 mm at 90 mm.
  check_identities(f.rig, f.model, X_EN, out, 1.0, 0.0015);
}

TEST_CASE("markers hidden in one eye only keep their identities and the pose",
          "[vision][perception]") {
  // The instrument between the two eyes' lines of sight: the right eye sees none of the bands,
  // the left eye sees all three. No pair can be triangulated and the whole images name
  // nothing, but the left eye's tracks carry on and their rays, with the prior, keep the pose.
  Fixture f;
  const Pose X_EN = test::needle_pose(Vector3(0.001, -0.001, 0.085), 0.2, 0.1, 0.9);
  test::SceneOptions options;
  for (int k = 0; k < 4; ++k) {
    options.seed = static_cast<std::uint32_t>(k + 1);
    REQUIRE(f.step(X_EN, options).needle.state == NeedleTrackState::kTracked);
  }
  std::vector<cv::Point> outline;
  for (int i = 0; i <= 40; ++i) {
    outline.push_back(f.rig.project(Eye::kRight, needle_point(X_EN, f.model, i / 40.0)));
  }
  const cv::Rect box = cv::boundingRect(outline);
  const auto cover = [&](cv::Mat& right) {
    cv::rectangle(right, cv::Rect(box.x - 15, box.y - 15, box.width + 30, box.height + 30),
                  cv::Scalar(100, 104, 108), cv::FILLED);
  };
  for (int k = 0; k < 8; ++k) {
    options.seed = static_cast<std::uint32_t>(k + 10);
    const PerceptionOutput out = f.step(X_EN, options, cover);
    INFO("frame " << k);
    CHECK(out.observation.stereo_count == 0);
    CHECK(out.observation.mode == TrackerMode::kWindowSearch);
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      INFO("marker " << m);
      CHECK(out.observation.markers[m].left.found);
      CHECK_FALSE(out.observation.markers[m].right.found);
      // Each left-eye observation is the right marker, not a neighbour.
      const cv::Point2d truth_px =
          f.rig.project(Eye::kLeft, X_EN * f.model.marker_N(kAllMarkers[m]));
      CHECK(cv::norm(out.observation.markers[m].left.p_px - truth_px) < 2.0);
    }
    REQUIRE(out.needle.state == NeedleTrackState::kPartial);
    for (MarkerId id : kAllMarkers) {
      const Vector3 truth = X_EN * f.model.marker_N(id);
      CHECK((out.needle.X_EN * f.model.marker_N(id) - truth).norm() < 0.002);
    }
  }
  // Uncovered, the stereo pairs are back at once.
  options.seed = 30;
  const PerceptionOutput back = f.step(X_EN, options);
  CHECK(back.observation.stereo_count == kMarkerCount);
  CHECK(back.needle.state == NeedleTrackState::kTracked);
}

}  // namespace needlepick
