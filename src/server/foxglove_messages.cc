#include "server/foxglove_messages.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "server/telemetry_json.h"

namespace needlepick::server {
namespace {

using nlohmann::json;

// Points along the arc drawn in the image: enough for a smooth curve of a few hundred px.
constexpr int kArcSamples = 24;

json color(double r, double g, double b, double a = 1.0) {
  return {{"r", r}, {"g", g}, {"b", b}, {"a", a}};
}

json point2(const cv::Point2d& p) { return {{"x", p.x}, {"y", p.y}}; }

json circle(std::uint64_t ns, const cv::Point2d& centre, double diameter_px, const json& outline) {
  return {{"timestamp", foxglove_time(ns)},  {"position", point2(centre)},
          {"diameter", diameter_px},         {"thickness", 2.0},
          {"fill_color", color(0, 0, 0, 0)}, {"outline_color", outline}};
}

std::vector<double> row_major(const cv::Matx33d& m) {
  return {m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2), m(2, 0), m(2, 1), m(2, 2)};
}

}  // namespace

json foxglove_time(std::uint64_t ns) {
  return {{"sec", ns / 1000000000ULL}, {"nsec", ns % 1000000000ULL}};
}

std::string foxglove_message_data(std::uint32_t subscription_id, std::uint64_t log_time_ns,
                                  std::string_view payload) {
  std::string bytes(1 + 4 + 8, '\0');
  bytes[0] = 0x01;
  for (int i = 0; i < 4; ++i) {
    bytes[static_cast<std::size_t>(1 + i)] = static_cast<char>((subscription_id >> (8 * i)) & 0xff);
  }
  for (int i = 0; i < 8; ++i) {
    bytes[static_cast<std::size_t>(5 + i)] = static_cast<char>((log_time_ns >> (8 * i)) & 0xff);
  }
  bytes.append(payload);
  return bytes;
}

int foxglove_log_level(std::string_view level) {
  if (level == "debug") return 1;
  if (level == "info") return 2;
  if (level == "warning") return 3;
  if (level == "error") return 4;
  if (level == "fatal") return 5;
  return 0;
}

json foxglove_log(std::uint64_t ns, std::string_view level, const std::string& message) {
  return {{"timestamp", foxglove_time(ns)},
          {"level", foxglove_log_level(level)},
          {"message", message},
          {"name", "needlepick"},
          {"file", ""},
          {"line", 0}};
}

std::optional<json> foxglove_compressed_image(std::uint64_t ns, const char* frame_id,
                                              const cv::Mat& bgr, int jpeg_quality) {
  if (bgr.empty()) return std::nullopt;
  std::vector<unsigned char> jpeg;
  if (!cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality})) {
    return std::nullopt;
  }
  return json{{"timestamp", foxglove_time(ns)},
              {"frame_id", frame_id},
              {"format", "jpeg"},
              {"data", base64(jpeg.data(), jpeg.size())}};
}

std::optional<json> foxglove_camera_calibration(std::uint64_t ns, const char* frame_id,
                                                const StereoRig& rig, Eye eye) {
  const cv::Matx33d& K = rig.K(eye);
  std::vector<double> D;
  const cv::Mat& d = rig.D(eye);
  for (int i = 0; i < static_cast<int>(d.total()); ++i) D.push_back(d.at<double>(i));
  if (D.size() > 8) return std::nullopt;
  const bool rational = D.size() > 5;
  D.resize(rational ? 8 : 5, 0.0);
  const std::vector<double> P = {K(0, 0), K(0, 1), K(0, 2), 0.0,     K(1, 0), K(1, 1),
                                 K(1, 2), 0.0,     K(2, 0), K(2, 1), K(2, 2), 0.0};
  return json{{"timestamp", foxglove_time(ns)},
              {"frame_id", frame_id},
              {"width", rig.image_size().width},
              {"height", rig.image_size().height},
              {"distortion_model", rational ? "rational_polynomial" : "plumb_bob"},
              {"D", D},
              {"K", row_major(K)},
              {"R", row_major(cv::Matx33d::eye())},
              {"P", P}};
}

json foxglove_image_annotations(std::uint64_t ns, const StereoRig& rig,
                                const ImageOverlay& overlay) {
  json circles = json::array();
  json points = json::array();
  if (overlay.observation != nullptr) {
    for (const StereoMarkerObservation& mk : overlay.observation->markers) {
      if (mk.left.found) circles.push_back(circle(ns, mk.left.p_px, 12.0, color(1, 0.2, 0.8)));
    }
  }
  if (overlay.X_EN != nullptr && overlay.needle != nullptr) {
    const Pose& X_EN = *overlay.X_EN;
    const NeedleModel& needle = *overlay.needle;
    json arc = json::array();
    bool in_front = true;
    for (int i = 0; i <= kArcSamples && in_front; ++i) {
      const Vector3 p_E = needle_point(X_EN, needle, static_cast<double>(i) / kArcSamples);
      in_front = rig.depth_m(Eye::kLeft, p_E) > 0.0;
      arc.push_back(point2(rig.project(Eye::kLeft, p_E)));
    }
    if (in_front) {
      points.push_back({{"timestamp", foxglove_time(ns)},
                        {"type", 3},  // LINE_STRIP
                        {"points", arc},
                        {"outline_color", color(0.2, 0.9, 1.0)},
                        {"outline_colors", json::array()},
                        {"fill_color", color(0, 0, 0, 0)},
                        {"thickness", 2.0}});
      const Vector3 grasp_E = needle_grasp_point(X_EN, needle);
      circles.push_back(circle(ns, rig.project(Eye::kLeft, grasp_E), 8.0, color(1.0, 0.8, 0.0)));
    }
  }
  json texts = json::array();
  if (overlay.tool != nullptr && overlay.tool->found) {
    // The band's blob as a circle of its area, and a label beside it.
    const ToolMarkerObservation& tool = *overlay.tool;
    const double radius_px = std::max(4.0, std::sqrt(tool.left_area_px / 3.14159265358979));
    const cv::Point2d c = tool.left_px;
    circles.push_back(circle(ns, c, 2.0 * radius_px, color(1.0, 0.5, 0.0)));
    texts.push_back({{"timestamp", foxglove_time(ns)},
                     {"position", point2(c + cv::Point2d(radius_px + 4.0, 0.0))},
                     {"text", "tool band"},
                     {"font_size", 12.0},
                     {"text_color", color(1.0, 0.5, 0.0)},
                     {"background_color", color(0, 0, 0, 0.5)}});
  }
  return {{"circles", circles}, {"points", points}, {"texts", texts}};
}

json foxglove_scene_update(std::uint64_t ns, const std::vector<std::array<Vector3, 4>>& boards_R,
                           const NeedleModel& needle, bool needle_tracked) {
  const json identity = {{"position", {{"x", 0.0}, {"y", 0.0}, {"z", 0.0}}},
                         {"orientation", {{"x", 0.0}, {"y", 0.0}, {"z", 0.0}, {"w", 1.0}}}};
  const auto point3 = [](const Vector3& p) {
    return json{{"x", p.x()}, {"y", p.y()}, {"z", p.z()}};
  };
  const auto entity = [&](const char* frame_id, const char* id, bool frame_locked) {
    return json{{"timestamp", foxglove_time(ns)},
                {"frame_id", frame_id},
                {"id", id},
                {"lifetime", {{"sec", 0}, {"nsec", 0}}},
                {"frame_locked", frame_locked},
                {"metadata", json::array()},
                {"arrows", json::array()},
                {"cubes", json::array()},
                {"spheres", json::array()},
                {"cylinders", json::array()},
                {"lines", json::array()},
                {"triangles", json::array()},
                {"texts", json::array()},
                {"models", json::array()}};
  };
  const auto line = [&](int type, json points, double thickness_m, const json& rgba) {
    return json{{"type", type},
                {"pose", identity},
                {"thickness", thickness_m},
                {"scale_invariant", false},
                {"points", std::move(points)},
                {"color", rgba},
                {"colors", json::array()},
                {"indices", json::array()}};
  };
  json workspace = entity("R", "workspace", false);
  for (const auto& corners : boards_R) {
    json outline = json::array();
    for (const Vector3& c : corners) outline.push_back(point3(c));
    workspace["lines"].push_back(line(1, outline, 0.0005, color(0.9, 0.9, 0.9)));  // LINE_LOOP
    // Two triangles: corners 0-1-2 and 0-2-3.
    json triangles = json::array();
    for (const int i : {0, 1, 2, 0, 2, 3})
      triangles.push_back(point3(corners[static_cast<std::size_t>(i)]));
    workspace["triangles"].push_back({{"pose", identity},
                                      {"points", triangles},
                                      {"color", color(0.8, 0.8, 0.8, 0.25)},
                                      {"colors", json::array()},
                                      {"indices", json::array()}});
  }
  json entities = json::array({workspace});
  json deletions = json::array();
  if (needle_tracked) {
    json arc = json::array();
    for (int i = 0; i <= kArcSamples; ++i) {
      arc.push_back(point3(needle.point_N(static_cast<double>(i) / kArcSamples)));
    }
    json wire = entity("N", "needle", true);
    wire["lines"].push_back(
        line(0, arc, needle.config().wire_diameter_m, color(0.2, 0.9, 1.0)));  // LINE_STRIP
    entities.push_back(wire);
  } else {
    deletions.push_back({{"timestamp", foxglove_time(ns)}, {"type", 0}, {"id", "needle"}});
  }
  return {{"deletions", deletions}, {"entities", entities}};
}

json foxglove_pose_in_frame(std::uint64_t ns, const char* frame_id, const Pose& X) {
  const Eigen::Quaterniond q(X.linear());
  return {{"timestamp", foxglove_time(ns)},
          {"frame_id", frame_id},
          {"pose",
           {{"position",
             {{"x", X.translation().x()}, {"y", X.translation().y()}, {"z", X.translation().z()}}},
            {"orientation", {{"x", q.x()}, {"y", q.y()}, {"z", q.z()}, {"w", q.w()}}}}}};
}

json foxglove_transform(std::uint64_t ns, const char* parent, const char* child,
                        const Pose& X_parent_child) {
  const Eigen::Quaterniond q(X_parent_child.linear());
  const Vector3& t = X_parent_child.translation();
  return {{"timestamp", foxglove_time(ns)},
          {"parent_frame_id", parent},
          {"child_frame_id", child},
          {"translation", {{"x", t.x()}, {"y", t.y()}, {"z", t.z()}}},
          {"rotation", {{"x", q.x()}, {"y", q.y()}, {"z", q.z()}, {"w", q.w()}}}};
}

}  // namespace needlepick::server
