// The Foxglove messages the server publishes (foxglove/schemas, JSON encoding): the binary
// Message Data frame byte by byte, log levels, images, calibrations from the rig, the left
// image's overlay projected with the rig, poses and transforms.
#include "server/foxglove_messages.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <string>

#include "vision/needle_model.h"

using namespace needlepick;
using namespace needlepick::server;

namespace {

StereoRig test_rig(int distortion_coefficients = 5) {
  const cv::Matx33d K(800.0, 0.0, 320.0, 0.0, 805.0, 240.0, 0.0, 0.0, 1.0);
  cv::Mat D = cv::Mat::zeros(1, distortion_coefficients, CV_64F);
  D.at<double>(0) = -0.1;
  D.at<double>(1) = 0.02;
  return StereoRig(K, D, K, D, cv::Matx33d::eye(), cv::Vec3d(-0.005, 0.0, 0.0), cv::Size(640, 480));
}

}  // namespace

TEST_CASE("foxglove messages: the Message Data frame is opcode, u32 id, u64 time, payload",
          "[server][foxglove]") {
  const std::string bytes = foxglove_message_data(0x01020304U, 0x1122334455667788ULL, "{}");
  const std::string expected = std::string("\x01", 1) + std::string("\x04\x03\x02\x01", 4) +
                               std::string("\x88\x77\x66\x55\x44\x33\x22\x11", 8) + "{}";
  CHECK(bytes == expected);
  CHECK(foxglove_message_data(7, 0, "").size() == 13);
}

TEST_CASE("foxglove messages: stamps split into sec and nsec", "[server][foxglove]") {
  const nlohmann::json t = foxglove_time(1766000000123456789ULL);
  CHECK(t["sec"] == 1766000000ULL);
  CHECK(t["nsec"] == 123456789ULL);
}

TEST_CASE("foxglove messages: log levels are Foxglove's", "[server][foxglove]") {
  CHECK(foxglove_log_level("debug") == 1);
  CHECK(foxglove_log_level("info") == 2);
  CHECK(foxglove_log_level("warning") == 3);
  CHECK(foxglove_log_level("error") == 4);
  CHECK(foxglove_log_level("fatal") == 5);
  CHECK(foxglove_log_level("loud") == 0);
  const nlohmann::json log = foxglove_log(5, "error", "IDLE -> FAULT (robot_io_error)");
  CHECK(log["level"] == 4);
  CHECK(log["message"] == "IDLE -> FAULT (robot_io_error)");
  CHECK(log["name"] == "needlepick");
  CHECK(log["timestamp"]["nsec"] == 5);
}

TEST_CASE("foxglove messages: an image is a JPEG, and nothing before the first frame",
          "[server][foxglove]") {
  CHECK_FALSE(foxglove_compressed_image(1, "E", cv::Mat()).has_value());
  const cv::Mat bgr(16, 16, CV_8UC3, cv::Scalar(10, 200, 30));
  const auto j = foxglove_compressed_image(2000000001ULL, "F", bgr);
  REQUIRE(j.has_value());
  CHECK((*j)["format"] == "jpeg");
  CHECK((*j)["frame_id"] == "F");
  CHECK((*j)["timestamp"]["sec"] == 2);
  CHECK((*j)["timestamp"]["nsec"] == 1);
  // FF D8 FF, the JPEG start of image, is "/9j/" in base64.
  CHECK((*j)["data"].get<std::string>().rfind("/9j/", 0) == 0);
}

TEST_CASE("foxglove messages: the calibration is the eye's raw camera", "[server][foxglove]") {
  const StereoRig rig = test_rig();
  const auto calibration = foxglove_camera_calibration(3, "E", rig, Eye::kLeft);
  REQUIRE(calibration.has_value());
  const nlohmann::json& c = *calibration;
  CHECK(c["frame_id"] == "E");
  CHECK(c["width"] == 640);
  CHECK(c["height"] == 480);
  CHECK(c["distortion_model"] == "plumb_bob");
  CHECK(c["D"] == nlohmann::json({-0.1, 0.02, 0.0, 0.0, 0.0}));
  CHECK(c["K"] == nlohmann::json({800.0, 0.0, 320.0, 0.0, 805.0, 240.0, 0.0, 0.0, 1.0}));
  CHECK(c["R"] == nlohmann::json({1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0}));
  CHECK(c["P"] ==
        nlohmann::json({800.0, 0.0, 320.0, 0.0, 0.0, 805.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0}));
  const auto r = foxglove_camera_calibration(3, "F", test_rig(8), Eye::kRight);
  REQUIRE(r.has_value());
  CHECK((*r)["distortion_model"] == "rational_polynomial");
  CHECK((*r)["D"].size() == 8);
  // Thin-prism (12) and tilted (14) models: Foxglove has no such distortion model.
  CHECK_FALSE(foxglove_camera_calibration(3, "F", test_rig(12), Eye::kRight).has_value());
}

TEST_CASE("foxglove messages: the overlay shows the markers found and the projected arc",
          "[server][foxglove]") {
  const StereoRig rig = test_rig();
  const NeedleModel needle;
  StereoObservation obs;
  obs.markers[0].left.found = true;
  obs.markers[0].left.p_px = {100.0, 120.0};
  obs.markers[2].left.found = true;
  obs.markers[2].left.p_px = {300.0, 220.0};
  obs.markers[1].right.found = true;  // the right eye's do not show on the left image
  Pose X_EN = Pose::Identity();
  X_EN.translation() = Vector3(0.0, 0.0, 0.12);

  ImageOverlay overlay;
  overlay.observation = &obs;
  const nlohmann::json markers_only = foxglove_image_annotations(42, rig, overlay);
  REQUIRE(markers_only["circles"].size() == 2);
  CHECK(markers_only["circles"][0]["position"]["x"] == 100.0);
  CHECK(markers_only["circles"][1]["position"]["y"] == 220.0);
  CHECK(markers_only["circles"][0]["timestamp"]["nsec"] == 42);
  CHECK(markers_only["points"].empty());

  overlay.X_EN = &X_EN;
  overlay.needle = &needle;
  const nlohmann::json with_arc = foxglove_image_annotations(42, rig, overlay);
  REQUIRE(with_arc["points"].size() == 1);
  const nlohmann::json& arc = with_arc["points"][0];
  CHECK(arc["type"] == 3);  // LINE_STRIP
  CHECK(arc["timestamp"]["nsec"] == 42);
  REQUIRE(arc["points"].size() == 25);
  const cv::Point2d tip = rig.project(Eye::kLeft, needle_point(X_EN, needle, 0.0));
  CHECK(arc["points"][0]["x"].get<double>() == Approx(tip.x));
  CHECK(arc["points"][0]["y"].get<double>() == Approx(tip.y));
  REQUIRE(with_arc["circles"].size() == 3);  // the markers and the grasp point
  const cv::Point2d grasp = rig.project(Eye::kLeft, needle_grasp_point(X_EN, needle));
  CHECK(with_arc["circles"][2]["position"]["x"].get<double>() == Approx(grasp.x));

  X_EN.translation() = Vector3(0.0, 0.0, -0.12);  // behind the eye: no arc
  CHECK(foxglove_image_annotations(42, rig, overlay)["points"].empty());
}

TEST_CASE("foxglove messages: the overlay shows the tool band found, sized by its blob",
          "[server][foxglove]") {
  const StereoRig rig = test_rig();
  ToolMarkerObservation tool;
  tool.left_px = {200.0, 150.0};
  tool.left_area_px = 314.159265358979;  // a disc of radius 10 px
  ImageOverlay overlay;
  overlay.tool = &tool;
  CHECK(foxglove_image_annotations(7, rig, overlay)["circles"].empty());  // not found
  CHECK(foxglove_image_annotations(7, rig, overlay)["texts"].empty());
  tool.found = true;
  const nlohmann::json j = foxglove_image_annotations(7, rig, overlay);
  REQUIRE(j["circles"].size() == 1);
  CHECK(j["circles"][0]["position"]["x"] == 200.0);
  CHECK(j["circles"][0]["diameter"].get<double>() == Approx(20.0));
  REQUIRE(j["texts"].size() == 1);
  CHECK(j["texts"][0]["text"] == "tool band");
  CHECK(j["texts"][0]["timestamp"]["nsec"] == 7);
  CHECK(j["texts"][0]["position"]["x"].get<double>() > 200.0);
}

TEST_CASE("foxglove messages: the scene draws the boards in R and the needle locked to N",
          "[server][foxglove]") {
  const NeedleModel needle;
  const std::vector<std::array<Vector3, 4>> boards = {
      {Vector3(0, 0, 0), Vector3(0.1, 0, 0), Vector3(0.1, 0.1, 0), Vector3(0, 0.1, 0)}};
  const nlohmann::json tracked = foxglove_scene_update(11, boards, needle, true);
  REQUIRE(tracked["entities"].size() == 2);
  const nlohmann::json& workspace = tracked["entities"][0];
  CHECK(workspace["frame_id"] == "R");
  CHECK(workspace["id"] == "workspace");
  REQUIRE(workspace["lines"].size() == 1);
  CHECK(workspace["lines"][0]["type"] == 1);  // LINE_LOOP
  CHECK(workspace["lines"][0]["points"][2]["x"] == 0.1);
  CHECK(workspace["triangles"][0]["points"].size() == 6);
  const nlohmann::json& wire = tracked["entities"][1];
  CHECK(wire["frame_id"] == "N");
  CHECK(wire["frame_locked"] == true);
  const nlohmann::json& strip = wire["lines"][0];
  CHECK(strip["type"] == 0);  // LINE_STRIP
  CHECK(strip["thickness"] == needle.config().wire_diameter_m);
  REQUIRE(strip["points"].size() == 25);
  CHECK(strip["points"][0]["x"].get<double>() == Approx(needle.point_N(0.0).x()));
  CHECK(strip["points"][24]["y"].get<double>() == Approx(needle.point_N(1.0).y()));
  CHECK(tracked["deletions"].empty());

  const nlohmann::json lost = foxglove_scene_update(11, boards, needle, false);
  CHECK(lost["entities"].size() == 1);
  REQUIRE(lost["deletions"].size() == 1);
  CHECK(lost["deletions"][0]["id"] == "needle");
  CHECK(lost["deletions"][0]["type"] == 0);  // MATCHING_ID
}

TEST_CASE("foxglove messages: poses and transforms carry the rotation as a unit quaternion",
          "[server][foxglove]") {
  Pose X = Pose::Identity();
  X.rotate(Eigen::AngleAxisd(0.5, Vector3::UnitZ()));
  X.translation() = Vector3(0.01, -0.02, 0.1);
  const nlohmann::json p = foxglove_pose_in_frame(9, "R", X);
  CHECK(p["frame_id"] == "R");
  CHECK(p["pose"]["position"]["z"] == 0.1);
  CHECK(p["pose"]["orientation"]["z"].get<double>() == Approx(std::sin(0.25)));
  CHECK(p["pose"]["orientation"]["w"].get<double>() == Approx(std::cos(0.25)));
  const nlohmann::json t = foxglove_transform(9, "R", "K", X);
  CHECK(t["parent_frame_id"] == "R");
  CHECK(t["child_frame_id"] == "K");
  CHECK(t["translation"]["y"] == -0.02);
  CHECK(t["rotation"]["w"].get<double>() == Approx(std::cos(0.25)));
}
