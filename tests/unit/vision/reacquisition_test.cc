#include <catch2/catch.hpp>

#include "synthetic_scene.h"
#include "vision/reacquisition.h"

namespace needlepick {
namespace {

MarkerBlob reacquisition_blob_at(const cv::Point2d& p_px) {
  MarkerBlob b;
  b.centroid_px = p_px;
  b.bbox = cv::Rect(static_cast<int>(p_px.x) - 8, static_cast<int>(p_px.y) - 3, 16, 6);
  b.length_px = 16.0;
  return b;
}

struct ReacquisitionFixture {
  StereoRig rig = test::load_test_rig();
  Triangulator triangulator{rig};
  NeedleModel model;
  MarkerTrackerConfig config;
  Reacquisition reacquisition{rig, triangulator, config.reacquire_half_px};
  EyeTracks tracks;
  std::array<Vector3, kMarkerCount> triple_E{};

  ReacquisitionFixture() {
    const Pose X_EN = test::needle_pose(Vector3(0.001, 0.0, 0.08), 0.1, 0.2, 0.4);
    for (MarkerId id : kAllMarkers) triple_E[index_of(id)] = X_EN * model.marker_N(id);
  }

  /// Starts marker `m`'s track in each eye at the projection of `p_E`.
  void see(std::size_t m, const Vector3& p_E, bool left = true, bool right = true) {
    if (left)
      tracks[kLeftEye][m].update(reacquisition_blob_at(rig.project(Eye::kLeft, p_E)), false, false);
    if (right)
      tracks[kRightEye][m].update(reacquisition_blob_at(rig.project(Eye::kRight, p_E)), false,
                                  false);
  }
};

}  // namespace

TEST_CASE("a lost marker's window is where the rigid needle moved by its visible markers puts it",
          "[vision][reacquisition]") {
  ReacquisitionFixture f;
  // The needle moved 3 mm sideways and turned 10° in its plane since the triple; the tip and
  // middle are tracked, the tail is lost in both eyes.
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.17, Vector3(0.0, 0.0, 1.0)).toRotationMatrix();
  const Vector3 centre = f.triple_E[1];
  std::array<Vector3, kMarkerCount> now_E{};
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    now_E[m] = centre + R * (f.triple_E[m] - centre) + Vector3(0.003, 0.0, 0.0);
  }
  f.see(0, now_E[0]);
  f.see(1, now_E[1]);
  REQUIRE(f.reacquisition.plan(f.tracks, true, f.triple_E, cv::Size(640, 480)));
  for (std::size_t e = 0; e < 2; ++e) {
    INFO("eye " << e);
    CHECK_FALSE(f.reacquisition.active(e, 0));
    CHECK_FALSE(f.reacquisition.active(e, 1));
    REQUIRE(f.reacquisition.active(e, 2));
    const cv::Point2d truth = f.rig.project(e == kLeftEye ? Eye::kLeft : Eye::kRight, now_E[2]);
    // Two visible markers fix the motion but for the rotation about their axis: close enough.
    CHECK(cv::norm(f.reacquisition.centre_px(e, 2) - truth) < 10.0);
    CHECK(f.reacquisition.window(e, 2).contains(
        cv::Point(static_cast<int>(truth.x), static_cast<int>(truth.y))));
    CHECK(f.reacquisition.window(e, 2).width == 121);
  }
  f.reacquisition.clear();
  CHECK_FALSE(f.reacquisition.active(kLeftEye, 2));
}

TEST_CASE("a marker lost in one eye only gets a window in that eye only",
          "[vision][reacquisition]") {
  ReacquisitionFixture f;
  f.see(0, f.triple_E[0]);
  f.see(1, f.triple_E[1]);
  f.see(2, f.triple_E[2], true, false);
  REQUIRE(f.reacquisition.plan(f.tracks, true, f.triple_E, cv::Size(640, 480)));
  CHECK_FALSE(f.reacquisition.active(kLeftEye, 2));
  REQUIRE(f.reacquisition.active(kRightEye, 2));
  CHECK(cv::norm(f.reacquisition.centre_px(kRightEye, 2) -
                 f.rig.project(Eye::kRight, f.triple_E[2])) < 0.5);
}

TEST_CASE("re-acquisition needs a triple, a marker seen in both eyes and a window in the image",
          "[vision][reacquisition]") {
  ReacquisitionFixture f;
  f.see(0, f.triple_E[0]);
  CHECK_FALSE(f.reacquisition.plan(f.tracks, false, f.triple_E, cv::Size(640, 480)));
  ReacquisitionFixture one_eye;
  one_eye.see(0, one_eye.triple_E[0], true, false);
  CHECK_FALSE(
      one_eye.reacquisition.plan(one_eye.tracks, true, one_eye.triple_E, cv::Size(640, 480)));
  // The tip seen 10 cm to the side of where the triple had it: the others fall off the image.
  ReacquisitionFixture moved;
  moved.see(0, moved.triple_E[0] + Vector3(0.1, 0.0, 0.0));
  CHECK_FALSE(moved.reacquisition.plan(moved.tracks, true, moved.triple_E, cv::Size(640, 480)));
}

}  // namespace needlepick
