// Stereo calibration on real photographs: the 9x6 stereo set that Debian's opencv-doc ships.
#include "calibration/stereo_calibration.h"

#include <catch2/catch.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

using namespace needlepick;

namespace {

const std::string kData = "/usr/share/doc/opencv-doc/examples/data/";

std::vector<StereoImagePair> opencv_doc_pairs() {
  std::vector<StereoImagePair> pairs;
  const auto left = glob_paths(kData + "left[01][0-9].jpg");
  const auto right = glob_paths(kData + "right[01][0-9].jpg");
  for (std::size_t i = 0; i < std::min(left.size(), right.size()); ++i) {
    pairs.push_back({left[i], right[i]});
  }
  return pairs;
}

// What OpenCV's own samples/cpp/stereo_calib.cpp computes on the same images (its flags).
double opencv_sample_rms(const std::vector<StereoImagePair>& pairs) {
  std::vector<std::vector<cv::Point2f>> pl, pr;
  cv::Size size;
  for (const auto& p : pairs) {
    const cv::Mat l = cv::imread(p.left.string(), cv::IMREAD_GRAYSCALE);
    const cv::Mat r = cv::imread(p.right.string(), cv::IMREAD_GRAYSCALE);
    std::vector<cv::Point2f> cl, cr;
    const int flags = cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE;
    if (!cv::findChessboardCorners(l, {9, 6}, cl, flags) ||
        !cv::findChessboardCorners(r, {9, 6}, cr, flags)) {
      continue;
    }
    const cv::TermCriteria crit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
    cv::cornerSubPix(l, cl, {11, 11}, {-1, -1}, crit);
    cv::cornerSubPix(r, cr, {11, 11}, {-1, -1}, crit);
    pl.push_back(cl);
    pr.push_back(cr);
    size = l.size();
  }
  std::vector<cv::Point3f> board;
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 9; ++j)
      board.emplace_back(0.025f * static_cast<float>(j), 0.025f * static_cast<float>(i), 0.0f);
  }
  const std::vector<std::vector<cv::Point3f>> object(pl.size(), board);
  cv::Mat K1 = cv::initCameraMatrix2D(object, pl, size, 0);
  cv::Mat K2 = cv::initCameraMatrix2D(object, pr, size, 0);
  cv::Mat D1, D2, R, T, E, F;
  return cv::stereoCalibrate(
      object, pl, pr, K1, D1, K2, D2, size, R, T, E, F,
      cv::CALIB_FIX_ASPECT_RATIO | cv::CALIB_ZERO_TANGENT_DIST | cv::CALIB_USE_INTRINSIC_GUESS |
          cv::CALIB_SAME_FOCAL_LENGTH | cv::CALIB_RATIONAL_MODEL | cv::CALIB_FIX_K3 |
          cv::CALIB_FIX_K4 | cv::CALIB_FIX_K5,
      cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-5));
}

}  // namespace

TEST_CASE("Stereo calibration of the opencv-doc photographs", "[calibration][stereo]") {
  const auto pairs = opencv_doc_pairs();
  REQUIRE(pairs.size() >= 10);
  const ChessboardSpec board{9, 6, 0.025};
  const Result<StereoCalibration> c = calibrate_stereo(pairs, board);
  REQUIRE(c.is_ok());
  CHECK(c->pairs_used >= 10);
  CHECK(c->image_size == cv::Size(640, 480));
  // Near what OpenCV's own sample procedure gives on these images.
  const double reference = opencv_sample_rms(pairs);
  INFO("ours " << c->rms_px << " px, OpenCV sample procedure " << reference << " px");
  CHECK(c->rms_px < 1.0);
  CHECK(c->rms_px < 1.5 * reference + 0.05);
  CHECK(c->rms_left_px < 1.0);
  CHECK(c->rms_right_px < 1.0);
  // The rig is a side-by-side pair: baseline mostly along x, rotation small.
  CHECK(std::abs(c->T.at<double>(0)) > 0.8 * c->baseline_m());
  CHECK(c->baseline_m() > 0.0);
  CHECK(cv::norm(c->R - cv::Mat::eye(3, 3, CV_64F)) < 0.2);
  for (const ViewReport& v : c->views) {
    if (v.used) CHECK(v.error_left_px > 0.0);
  }

  SECTION("file written with every field") {
    const auto path = std::filesystem::temp_directory_path() / "needlepick_stereo_test.yaml";
    save_stereo_calibration(path, *c, board);
    cv::FileStorage fs(path.string(), cv::FileStorage::READ);
    for (const char* key : {"K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"}) {
      cv::Mat m;
      fs[key] >> m;
      CHECK_FALSE(m.empty());
    }
    cv::Size s;
    fs["image_size"] >> s;
    CHECK(s == cv::Size(640, 480));
    std::filesystem::remove(path);
  }
}

TEST_CASE("Stereo calibration rejects and reports pairs without the board",
          "[calibration][stereo]") {
  auto pairs = opencv_doc_pairs();
  REQUIRE(pairs.size() >= 4);
  // A blank image as the right half of one pair.
  const auto blank = std::filesystem::temp_directory_path() / "needlepick_blank.png";
  cv::imwrite(blank.string(), cv::Mat(480, 640, CV_8UC1, cv::Scalar(128)));
  pairs[1].right = blank;
  const Result<StereoCalibration> c = calibrate_stereo(pairs, {9, 6, 0.025});
  REQUIRE(c.is_ok());
  CHECK_FALSE(c->views[1].used);
  CHECK_THAT(c->views[1].rejected_reason, Catch::Contains("board not found"));

  SECTION("too few usable pairs is an error listing why") {
    const std::vector<StereoImagePair> few{{pairs[0].left, blank}, {blank, pairs[2].right}};
    const auto bad = calibrate_stereo(few, {9, 6, 0.025});
    REQUIRE_FALSE(bad.is_ok());
    CHECK_THAT(bad.status().message(), Catch::Contains("at least 3"));
    CHECK_THAT(bad.status().message(), Catch::Contains("board not found"));
  }
  SECTION("wrong board size finds nothing") {
    const auto bad = calibrate_stereo(pairs, {7, 5, 0.025});
    CHECK_FALSE(bad.is_ok());
  }
  std::filesystem::remove(blank);
}
