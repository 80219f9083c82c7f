#include <unistd.h>
#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/calib3d.hpp>
#include <random>
#include <string>

#include "core/config.h"
#include "synthetic_scene.h"
#include "vision/stereo_rig.h"

namespace needlepick {
namespace {

std::filesystem::path temp_dir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("needlepick_vision_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir;
}

/// Writes a stereo YAML with the nominal rig's fields, letting a test replace or drop one.
void write_yaml(const std::filesystem::path& path, const std::map<std::string, cv::Mat>& replace,
                const std::string& drop = "", bool with_size = true,
                cv::Size size = cv::Size(640, 480)) {
  const StereoRig rig = test::load_test_rig();
  std::map<std::string, cv::Mat> fields = {{"K1", cv::Mat(rig.K1())},  {"D1", rig.D1()},
                                           {"K2", cv::Mat(rig.K2())},  {"D2", rig.D2()},
                                           {"R", cv::Mat(rig.R_FE())}, {"T", cv::Mat(rig.t_FE())}};
  for (const auto& [k, v] : replace) fields[k] = v;
  cv::FileStorage fs(path.string(), cv::FileStorage::WRITE);
  if (with_size) fs << "image_size" << size;
  for (const auto& [k, v] : fields) {
    if (k != drop) fs << k << v;
  }
}

std::string load_error_field(const std::filesystem::path& path,
                             std::optional<cv::Size> expected = std::nullopt) {
  try {
    StereoRig::load(path, expected);
  } catch (const ConfigError& e) {
    CHECK(e.file() == path.string());
    return e.field().empty() ? "<file>" : e.field();
  }
  return "<no error>";
}

}  // namespace

TEST_CASE("shipped endoscope calibration matches the documented simulated endoscope",
          "[vision][stereo_rig]") {
  const StereoRig rig = test::load_test_rig();
  CHECK(rig.image_size() == cv::Size(640, 480));
  CHECK(rig.baseline_m() == Approx(0.0055).margin(0.0002));
  const double hfov = 2.0 * std::atan(0.5 * rig.image_size().width / rig.K1()(0, 0));
  CHECK(hfov > 60.0 * CV_PI / 180.0);
  CHECK(hfov < 70.0 * CV_PI / 180.0);
  // The right camera sits to the right of the left one (+x in E): p_F = R p_E + T, centre of F
  // in E is -R^T T.
  const cv::Vec3d c_F_in_E = -(rig.R_FE().t() * rig.t_FE());
  CHECK(c_F_in_E[0] > 0.005);
}

TEST_CASE("stereo YAML save/load round trip keeps every matrix", "[vision][stereo_rig]") {
  const StereoRig rig = test::load_test_rig();
  const auto path = temp_dir("rig") / "roundtrip.yaml";
  rig.save(path);
  const StereoRig back = StereoRig::load(path, cv::Size(640, 480));
  CHECK(cv::norm(back.K1() - rig.K1()) < 1e-12);
  CHECK(cv::norm(back.K2() - rig.K2()) < 1e-12);
  CHECK(cv::norm(back.D1(), rig.D1()) < 1e-15);
  CHECK(cv::norm(back.D2(), rig.D2()) < 1e-15);
  CHECK(cv::norm(back.R_FE() - rig.R_FE()) < 1e-15);
  CHECK(cv::norm(back.t_FE() - rig.t_FE()) < 1e-15);
  CHECK(cv::norm(back.rectification().P2 - rig.rectification().P2) < 1e-9);
  CHECK(cv::norm(back.rectification().Q - rig.rectification().Q) < 1e-9);
  CHECK(back.image_size() == rig.image_size());
}

TEST_CASE("rectification is recomputed when absent and makes rows agree", "[vision][stereo_rig]") {
  const auto path = temp_dir("rig") / "minimal.yaml";
  write_yaml(path, {});
  const StereoRig minimal = StereoRig::load(path);
  const StereoRig full = test::load_test_rig();
  CHECK(cv::norm(minimal.rectification().R1 - full.rectification().R1) < 1e-9);
  CHECK(cv::norm(minimal.rectification().P1 - full.rectification().P1) < 1e-6);

  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ux(-0.02, 0.02), uz(0.05, 0.15);
  for (int i = 0; i < 50; ++i) {
    const Vector3 p(ux(rng), ux(rng), uz(rng));
    std::vector<cv::Point2d> l, r, lr, rr;
    l.push_back(minimal.project(Eye::kLeft, p));
    r.push_back(minimal.project(Eye::kRight, p));
    minimal.rectify(Eye::kLeft, l, lr);
    minimal.rectify(Eye::kRight, r, rr);
    CHECK(std::abs(lr[0].y - rr[0].y) < 1e-6);
    CHECK(lr[0].x > rr[0].x);  // positive disparity in front of the rig
  }
  cv::Mat mx, my;
  minimal.rectification_maps(Eye::kRight, mx, my);
  CHECK(mx.size() == cv::Size(640, 480));
  CHECK(mx.type() == CV_32FC1);
}

TEST_CASE("projection without distortion is the pinhole model", "[vision][stereo_rig]") {
  const cv::Matx33d K(400, 0, 300, 0, 410, 200, 0, 0, 1);
  const cv::Mat D = cv::Mat::zeros(1, 5, CV_64F);
  const StereoRig rig(K, D, K, D, cv::Matx33d::eye(), cv::Vec3d(-0.005, 0, 0), cv::Size(600, 400));
  const cv::Point2d l = rig.project(Eye::kLeft, Vector3(0.01, -0.02, 0.1));
  CHECK(l.x == Approx(300 + 400 * 0.1));
  CHECK(l.y == Approx(200 - 410 * 0.2));
  const cv::Point2d r = rig.project(Eye::kRight, Vector3(0.01, -0.02, 0.1));
  CHECK(r.x == Approx(300 + 400 * 0.05));
  std::vector<cv::Point2d> und;
  rig.undistort(Eye::kLeft, {l}, und);
  CHECK(cv::norm(und[0] - l) < 1e-9);
}

TEST_CASE("corrupt or incomplete stereo YAML is rejected naming the field",
          "[vision][stereo_rig]") {
  const auto dir = temp_dir("rig_bad");
  const auto path = dir / "bad.yaml";
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const StereoRig rig = test::load_test_rig();

  SECTION("missing node") {
    write_yaml(path, {}, "K2");
    CHECK(load_error_field(path) == "K2");
    write_yaml(path, {}, "T");
    CHECK(load_error_field(path) == "T");
    write_yaml(path, {}, "", false);
    CHECK(load_error_field(path) == "image_size");
  }
  SECTION("wrong matrix size") {
    write_yaml(path, {{"K1", cv::Mat::eye(4, 3, CV_64F)}});
    CHECK(load_error_field(path) == "K1");
    write_yaml(path, {{"D1", cv::Mat::zeros(1, 3, CV_64F)}});
    CHECK(load_error_field(path) == "D1");
    write_yaml(path, {{"T", cv::Mat::zeros(2, 1, CV_64F)}});
    CHECK(load_error_field(path) == "T");
  }
  SECTION("NaN") {
    cv::Mat K = cv::Mat(rig.K1()).clone();
    K.at<double>(0, 2) = nan;
    write_yaml(path, {{"K1", K}});
    CHECK(load_error_field(path) == "K1");
    cv::Mat D = rig.D2().clone();
    D.at<double>(0, 1) = nan;
    write_yaml(path, {{"D2", D}});
    CHECK(load_error_field(path) == "D2");
  }
  SECTION("R is not a rotation") {
    cv::Mat R = cv::Mat(rig.R_FE()).clone();
    R.at<double>(0, 0) = 1.1;
    write_yaml(path, {{"R", R}});
    CHECK(load_error_field(path) == "R");
    write_yaml(path, {{"R", cv::Mat(cv::Matx33d(1, 0, 0, 0, 1, 0, 0, 0, -1))}});  // reflection
    CHECK(load_error_field(path) == "R");
  }
  SECTION("non-positive focal length") {
    cv::Mat K = cv::Mat(rig.K2()).clone();
    K.at<double>(1, 1) = -500.0;
    write_yaml(path, {{"K2", K}});
    CHECK(load_error_field(path) == "K2");
  }
  SECTION("zero baseline") {
    write_yaml(path, {{"T", cv::Mat::zeros(3, 1, CV_64F)}});
    CHECK(load_error_field(path) == "T");
  }
  SECTION("image size mismatch") {
    write_yaml(path, {});
    CHECK(load_error_field(path, cv::Size(1920, 1080)) == "image_size");
    CHECK_NOTHROW(StereoRig::load(path, cv::Size(640, 480)));
  }
  SECTION("not a FileStorage file, or no file") {
    std::ofstream(path) << "{ this is : [ not yaml";
    CHECK(load_error_field(path) == "<file>");
    CHECK(load_error_field(dir / "does_not_exist.yaml") == "<file>");
  }
  SECTION("partial rectification data") {
    write_yaml(path, {{"R1", cv::Mat::eye(3, 3, CV_64F)}});
    CHECK(load_error_field(path) == "R2");
  }
  SECTION("constructor validates too") {
    CHECK_THROWS_AS(StereoRig(rig.K1(), rig.D1(), rig.K2(), rig.D2(), rig.R_FE(),
                              cv::Vec3d(0, 0, 0), rig.image_size()),
                    std::invalid_argument);
  }
}

}  // namespace needlepick
