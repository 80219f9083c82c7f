#include <catch2/catch.hpp>
#include <opencv2/imgproc.hpp>

#include "synthetic_scene.h"
#include "vision/marker_detector.h"

namespace needlepick {
namespace {

constexpr int kShift = 4;
cv::Point fx(double x, double y) {
  return {static_cast<int>(std::lround(x * 16)), static_cast<int>(std::lround(y * 16))};
}

cv::Mat tissue(cv::Size size = cv::Size(640, 480)) {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  test::SceneOptions options;
  options.needle = false;
  cv::Mat left, right;
  test::render_scene(rig, model, Pose::Identity(), options, left, right);
  cv::Mat out;
  cv::resize(left, out, size);
  return out;
}

const cv::Scalar kGreen(55, 175, 60);

}  // namespace

TEST_CASE("green blobs are found with sub-pixel centroids", "[vision][detector]") {
  MarkerDetector detector;
  cv::Mat image(480, 640, CV_8UC3, cv::Scalar(135, 115, 205));
  const cv::Point2d a(100.3, 200.7), b(401.85, 77.15);
  cv::circle(image, fx(a.x, a.y), 5 * 16, kGreen, cv::FILLED, cv::LINE_AA, kShift);
  cv::ellipse(image, fx(b.x, b.y), cv::Size(9 * 16, 3 * 16), 30.0, 0.0, 360.0, kGreen, cv::FILLED,
              cv::LINE_AA, kShift);
  cv::GaussianBlur(image, image, cv::Size(0, 0), 0.8);
  std::vector<MarkerBlob> blobs;
  detector.detect(image, blobs);
  REQUIRE(blobs.size() == 2);
  const MarkerBlob& disc = cv::norm(blobs[0].centroid_px - a) < 5 ? blobs[0] : blobs[1];
  const MarkerBlob& band = cv::norm(blobs[0].centroid_px - a) < 5 ? blobs[1] : blobs[0];
  CHECK(cv::norm(disc.centroid_px - a) < 0.05);
  // cv::ellipse draws a polygon approximation, which itself moves the centroid by ~0.05 px.
  CHECK(cv::norm(band.centroid_px - b) < 0.1);
  CHECK(band.elongation > 2.0);
  CHECK(disc.elongation < 1.3);
  CHECK(disc.greenness > 0.2);
}

TEST_CASE("tissue, grey metal, highlights and long green edges are rejected",
          "[vision][detector]") {
  MarkerDetector detector;
  cv::Mat image = tissue();
  const cv::Scalar distractors[] = {
      cv::Scalar(120, 90, 220),   // pink
      cv::Scalar(60, 40, 170),    // red
      cv::Scalar(150, 150, 155),  // grey metal
      cv::Scalar(95, 100, 105),   // dark metal
      cv::Scalar(250, 252, 255),  // specular highlight
      cv::Scalar(90, 140, 190),   // fatty yellowish tissue
  };
  int k = 0;
  for (const cv::Scalar& c : distractors) {
    cv::circle(image, fx(60.0 + 90.0 * k, 100.0), 12 * 16, c, cv::FILLED, cv::LINE_AA, kShift);
    ++k;
  }
  // A long thin green line (a suture thread, a green drape edge) is not a marker band.
  cv::line(image, fx(50, 400), fx(600, 380), kGreen, 3, cv::LINE_AA, kShift);
  std::vector<MarkerBlob> blobs;
  detector.detect(image, blobs);
  CHECK(blobs.empty());

  cv::circle(image, fx(320.0, 250.0), 4 * 16, kGreen, cv::FILLED, cv::LINE_AA, kShift);
  detector.detect(image, blobs);
  REQUIRE(blobs.size() == 1);
  CHECK(cv::norm(blobs[0].centroid_px - cv::Point2d(320.0, 250.0)) < 0.1);
}

TEST_CASE("an empty textured scene with distractors yields no blobs", "[vision][detector]") {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  MarkerDetector detector;
  for (std::uint32_t seed = 1; seed <= 5; ++seed) {
    test::SceneOptions options;
    options.needle = false;
    options.distractors = true;
    options.seed = seed;
    options.noise_std = 6.0;
    cv::Mat left, right;
    test::render_scene(rig, model, Pose::Identity(), options, left, right);
    std::vector<MarkerBlob> blobs;
    detector.detect(left, blobs);
    CHECK(blobs.empty());
    detector.detect(right, blobs);
    CHECK(blobs.empty());
  }
}

TEST_CASE("window search agrees with full search, also when a window cuts a blob",
          "[vision][detector]") {
  MarkerDetector detector;
  cv::Mat image = tissue();
  const cv::Point2d c(300.4, 220.6);
  cv::ellipse(image, fx(c.x, c.y), cv::Size(8 * 16, 3 * 16), -20.0, 0.0, 360.0, kGreen, cv::FILLED,
              cv::LINE_AA, kShift);
  std::vector<MarkerBlob> full, windowed;
  detector.detect(image, full);
  REQUIRE(full.size() == 1);
  detector.detect_in_windows(image, {cv::Rect(280, 200, 40, 40)}, windowed);
  REQUIRE(windowed.size() == 1);
  CHECK(cv::norm(windowed[0].centroid_px - full[0].centroid_px) < 1e-9);
  // The window's right edge runs through the blob; the blob is re-measured whole.
  detector.detect_in_windows(image, {cv::Rect(270, 195, 33, 40)}, windowed);
  REQUIRE(windowed.size() == 1);
  CHECK(cv::norm(windowed[0].centroid_px - full[0].centroid_px) < 1e-9);
  // A window that holds only a sliver of the band (a lost marker's wide re-acquisition
  // window brushing its neighbour) still measures the whole band, and next to the window that
  // holds the whole band it is reported once: never a second, shorter copy.
  const cv::Rect sliver(int(full[0].bbox.br().x) - 4, 190, 40, 60);
  detector.detect_in_windows(image, {sliver}, windowed);
  REQUIRE(windowed.size() == 1);
  CHECK(cv::norm(windowed[0].centroid_px - full[0].centroid_px) < 1e-9);
  detector.detect_in_windows(image, {sliver, cv::Rect(280, 200, 40, 40)}, windowed);
  REQUIRE(windowed.size() == 1);
  CHECK(cv::norm(windowed[0].centroid_px - full[0].centroid_px) < 1e-9);
  // Two overlapping windows report the blob once; a window elsewhere reports nothing.
  detector.detect_in_windows(image, {cv::Rect(280, 200, 40, 40), cv::Rect(285, 205, 40, 40)},
                             windowed);
  CHECK(windowed.size() == 1);
  detector.detect_in_windows(image, {cv::Rect(10, 10, 50, 50)}, windowed);
  CHECK(windowed.empty());
  // Windows partly outside the image are clipped, not rejected.
  detector.detect_in_windows(image, {cv::Rect(-20, -20, 50, 50)}, windowed);
  CHECK(windowed.empty());
}

TEST_CASE("markers stay detectable under the paper's dim light", "[vision][detector]") {
  const StereoRig rig = test::load_test_rig();
  const NeedleModel model;
  test::SceneOptions options;
  options.brightness = 0.35;
  cv::Mat left, right;
  test::render_scene(rig, model, test::needle_pose(Vector3(0.0, 0.0, 0.08), 0.2, -0.1, 0.5),
                     options, left, right);
  MarkerDetector detector;
  std::vector<MarkerBlob> blobs;
  detector.detect(left, blobs);
  CHECK(blobs.size() == 3);
}

TEST_CASE("detector rejects inconsistent settings", "[vision][detector]") {
  MarkerDetectorConfig c;
  c.hue_min_deg = 170.0;
  c.hue_max_deg = 90.0;
  CHECK_THROWS_AS(MarkerDetector(c), std::invalid_argument);
  c = {};
  c.max_blobs = 0;
  CHECK_THROWS_AS(MarkerDetector(c), std::invalid_argument);
}

}  // namespace needlepick
