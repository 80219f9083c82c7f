#include <catch2/catch.hpp>
#include <cmath>

#include "synthetic_scene.h"
#include "vision/marker_tracker.h"

namespace needlepick {
namespace {

const Duration kTrackerFramePeriod = from_seconds(0.04);

struct TrackerFixture {
  StereoRig rig = test::load_test_rig();
  NeedleModel model;
  Triangulator triangulator{rig};
  MarkerTracker tracker;
  std::int64_t frame = 0;

  explicit TrackerFixture(const MarkerTrackerConfig& config = {})
      : tracker(rig, model, triangulator, MarkerDetectorConfig{}, config) {}

  /// The needle drifting slowly sideways and spinning in its plane.
  Pose pose_at(std::int64_t k) const {
    return test::needle_pose(Vector3(-0.004 + 0.0002 * static_cast<double>(k), 0.001, 0.085), 0.2,
                             -0.1, 0.5 + 0.01 * static_cast<double>(k));
  }

  StereoObservation step(const Pose& X_EN, test::SceneOptions options = {}) {
    options.seed = static_cast<std::uint32_t>(frame + 1);
    cv::Mat left, right;
    test::render_scene(rig, model, X_EN, options, left, right);
    StereoObservation out;
    tracker.step(left, right, kTrackerFramePeriod * frame++, out);
    return out;
  }

  /// Each marker found is the right one: within 1 px of its true projection in each eye.
  void check_identities(const Pose& X_EN, const StereoObservation& out) const {
    for (MarkerId id : kAllMarkers) {
      const StereoMarkerObservation& o = out.markers[index_of(id)];
      const Vector3 truth_E = X_EN * model.marker_N(id);
      INFO("marker " << marker_name(id));
      if (o.left.found) CHECK(cv::norm(o.left.p_px - rig.project(Eye::kLeft, truth_E)) < 1.0);
      if (o.right.found) CHECK(cv::norm(o.right.p_px - rig.project(Eye::kRight, truth_E)) < 1.0);
    }
  }
};

}  // namespace

TEST_CASE("the tracker acquires by a whole-image search, then tracks in predicted windows",
          "[vision][marker_tracker]") {
  TrackerFixture f;
  const StereoObservation first = f.step(f.pose_at(0));
  CHECK(first.search == SearchMode::kWholeImages);
  CHECK(first.mode == TrackerMode::kFullSearch);
  CHECK(first.stereo_count == kMarkerCount);
  f.check_identities(f.pose_at(0), first);
  for (std::int64_t k = 1; k < 10; ++k) {
    INFO("frame " << k);
    const StereoObservation out = f.step(f.pose_at(k));
    CHECK(out.search == SearchMode::kPredictedWindows);
    CHECK(out.mode == TrackerMode::kTracking);
    CHECK(out.stereo_count == kMarkerCount);
    // Windows see only the markers, not the whole image's blobs.
    CHECK(out.candidates_left <= kMarkerCount);
    f.check_identities(f.pose_at(k), out);
    for (const StereoMarkerObservation& o : out.markers) {
      CHECK(o.confidence > 0.0);
      CHECK(o.confidence <= 1.0);
      CHECK(o.epipolar_error_px < f.tracker.config().epipolar_tolerance_px);
    }
  }
}

TEST_CASE(
    "a marker hidden for a while keeps the others' identities and is re-acquired in its "
    "window with its own",
    "[vision][marker_tracker]") {
  TrackerFixture f;
  std::int64_t k = 0;
  for (; k < 5; ++k) REQUIRE(f.step(f.pose_at(k)).stereo_count == kMarkerCount);
  test::SceneOptions hidden;
  hidden.occluded = {false, false, true};  // the tail under the instrument
  // Lost from frame 8 on (two frames coasting); frames 12 and 17 would search whole images
  // periodically (full_search_every_frames 5), so the tail comes back on frame 16.
  for (; k < 16; ++k) {
    INFO("frame " << k);
    const StereoObservation out = f.step(f.pose_at(k), hidden);
    CHECK(out.stereo_count == 2);
    CHECK(out.markers[0].stereo);
    CHECK(out.markers[1].stereo);
    CHECK_FALSE(out.markers[2].stereo);
    // Windows with the tail's re-acquisition window; the periodic whole-image search names no
    // more markers than the windows do, so it never replaces them.
    CHECK(out.search == SearchMode::kPredictedWindows);
    f.check_identities(f.pose_at(k), out);
  }
  const StereoObservation back = f.step(f.pose_at(k));
  CHECK(back.search == SearchMode::kPredictedWindows);
  CHECK(back.stereo_count == kMarkerCount);
  f.check_identities(f.pose_at(k), back);
}

TEST_CASE("the tracker searches whole images when it loses every marker and names them again",
          "[vision][marker_tracker]") {
  TrackerFixture f;
  std::int64_t k = 0;
  for (; k < 3; ++k) REQUIRE(f.step(f.pose_at(k)).stereo_count == kMarkerCount);
  test::SceneOptions empty;
  empty.needle = false;
  for (; k < 8; ++k) {
    const StereoObservation out = f.step(f.pose_at(k), empty);
    CHECK(out.stereo_count == 0);
  }
  // All tracks lost by now (max_coast_frames 2): whole images.
  CHECK(f.step(f.pose_at(k++), empty).search == SearchMode::kWholeImages);
  const StereoObservation again = f.step(f.pose_at(k));
  CHECK(again.search == SearchMode::kWholeImages);
  CHECK(again.stereo_count == kMarkerCount);
  f.check_identities(f.pose_at(k), again);
  f.tracker.reset();
  CHECK(f.step(f.pose_at(++k)).search == SearchMode::kWholeImages);
}

TEST_CASE(
    "manual initialisation waits for ROIs, names markers by them and never searches whole "
    "images",
    "[vision][marker_tracker]") {
  MarkerTrackerConfig config;
  config.initialisation = "manual";
  TrackerFixture f(config);
  const StereoObservation idle = f.step(f.pose_at(0));
  CHECK(idle.search == SearchMode::kNone);
  CHECK(idle.mode == TrackerMode::kIdle);
  CHECK(idle.stereo_count == 0);
  // A box around each marker, by MarkerId: the names come from the ROI slots.
  std::array<cv::Rect, kMarkerCount> left_rois, right_rois;
  for (MarkerId id : kAllMarkers) {
    const Vector3 p_E = f.pose_at(1) * f.model.marker_N(id);
    const cv::Point2d l = f.rig.project(Eye::kLeft, p_E), r = f.rig.project(Eye::kRight, p_E);
    left_rois[index_of(id)] =
        cv::Rect(static_cast<int>(l.x) - 12, static_cast<int>(l.y) - 12, 25, 25);
    right_rois[index_of(id)] =
        cv::Rect(static_cast<int>(r.x) - 12, static_cast<int>(r.y) - 12, 25, 25);
  }
  f.tracker.initialise_from_rois(left_rois, right_rois);
  const StereoObservation from_rois = f.step(f.pose_at(1));
  CHECK(from_rois.search == SearchMode::kRois);
  CHECK(from_rois.mode == TrackerMode::kWindowSearch);
  CHECK(from_rois.stereo_count == kMarkerCount);
  f.check_identities(f.pose_at(1), from_rois);
  for (std::int64_t k = 2; k < 6; ++k) {
    const StereoObservation out = f.step(f.pose_at(k));
    CHECK(out.search == SearchMode::kPredictedWindows);
    CHECK(out.stereo_count == kMarkerCount);
    f.check_identities(f.pose_at(k), out);
  }
  test::SceneOptions hidden;
  hidden.occluded = {true, false, false};
  for (std::int64_t k = 6; k < 12; ++k) {
    const StereoObservation out = f.step(f.pose_at(k), hidden);
    CHECK(out.search != SearchMode::kWholeImages);
    CHECK_FALSE(out.markers[0].stereo);
  }
  // The tip lost: it is looked for in the grown window and found there again.
  const StereoObservation back = f.step(f.pose_at(12));
  CHECK(back.search == SearchMode::kGrownWindows);
  CHECK(back.markers[0].stereo);
  f.check_identities(f.pose_at(12), back);
}

TEST_CASE("the tracker rejects a bad configuration naming the field", "[vision][marker_tracker]") {
  MarkerTrackerConfig config;
  config.full_search_every_frames = 0;
  CHECK_THROWS_WITH(TrackerFixture(config), Catch::Contains("full_search_every_frames"));
  config = {};
  config.initialisation = "auto";
  CHECK_THROWS_WITH(TrackerFixture(config), Catch::Contains("initialisation"));
}

}  // namespace needlepick
