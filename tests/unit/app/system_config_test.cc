// The system file loader: the shipped files load, and hostile values are ConfigErrors naming the
// field (never another exception).
#include "app/system_config.h"

#include <catch2/catch.hpp>
#include <string>

#include "support/shipped_config.h"

using namespace needlepick;
using namespace needlepick::app;

namespace {

const std::filesystem::path kPath = std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "test.json";

nlohmann::json shipped() {
  return load_json_file(default_system_config_path(shipped_config_dir()));
}

std::string field_of_error(const nlohmann::json& doc) {
  try {
    (void)parse_system_config(doc, kPath);
  } catch (const ConfigError& e) {
    return e.field();
  }
  return "<no error>";
}

}  // namespace

TEST_CASE("system config: the shipped files load", "[app][config]") {
  const SystemConfig c = parse_system_config(shipped(), kPath);
  CHECK(c.robot_io.backend == "sim");
  CHECK(c.kinematics_file == kPath.parent_path() / "robot/psm_lnd400006.json");
  CHECK(load_system_config(std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "system.dvrk.json")
            .robot_io.backend == "dvrk");
}

TEST_CASE("system config: a file name the file system refuses is a ConfigError", "[app][config]") {
  // Found while writing the config fuzz target (corpus regression_*name_too_long):
  // std::filesystem::exists threw filesystem_error (ENAMETOOLONG) out of the loader.
  nlohmann::json doc = shipped();
  doc["robot"]["kinematics"] = std::string(300, 'a');
  CHECK(field_of_error(doc) == "/robot/kinematics");
  doc = shipped();
  doc["robot_io"]["sim"]["config"] = std::string(300, 'b');
  CHECK(field_of_error(doc) == "/robot_io/sim");
}

TEST_CASE("system config: integers above INT64_MAX are out of range", "[app][config]") {
  nlohmann::json doc = shipped();
  doc["pipeline"] = {{"control_cpu", 18446744073709551615ULL}};
  CHECK(field_of_error(doc) == "/pipeline/control_cpu");
}

TEST_CASE("system config: the camera section", "[app][config]") {
  SECTION("absent: the simulated endoscope") {
    const SystemConfig c = parse_system_config(shipped(), kPath);
    CHECK(c.camera.source == "sim");
    CHECK_FALSE(c.camera.with_sim_robot);
    CHECK(c.camera.sim_renderer.empty());
  }
  SECTION("video: two files relative to the system file, devices and pipelines as written") {
    nlohmann::json doc = shipped();
    doc["camera"] = {{"source", "video"}, {"left", "rec/left.avi"}, {"right", "/abs/right.avi"}};
    const CameraConfig c = parse_system_config(doc, kPath).camera;
    CHECK(c.left == (kPath.parent_path() / "rec/left.avi").string());
    CHECK(c.right == "/abs/right.avi");
    CHECK(c.layout == "two_streams");
    CHECK(c.max_skew_s == Approx(0.02));
    doc["camera"] = {{"source", "device"},
                     {"left", "/dev/video2"},
                     {"layout", "side_by_side"},
                     {"frame_rate_hz", 30}};
    const CameraConfig d = parse_system_config(doc, kPath).camera;
    CHECK(d.left == "/dev/video2");
    CHECK(d.right.empty());
    CHECK(d.frame_rate_hz == 30.0);
    doc["camera"] = {{"source", "gstreamer"},
                     {"left", "v4l2src device=/dev/video0 ! videoconvert ! appsink"},
                     {"right", "v4l2src device=/dev/video1 ! videoconvert ! appsink"}};
    CHECK(parse_system_config(doc, kPath).camera.left.rfind("v4l2src", 0) == 0);
  }
  SECTION("images: a frame rate by default") {
    nlohmann::json doc = shipped();
    doc["camera"] = {
        {"source", "images"}, {"left", "L/*.png"}, {"right", "R/*.png"}, {"with_sim_robot", true}};
    const CameraConfig c = parse_system_config(doc, kPath).camera;
    CHECK(c.frame_rate_hz == 25.0);
    CHECK(c.with_sim_robot);
  }
  SECTION("mcap: a recording relative to the system file, played at its own speed") {
    nlohmann::json doc = shipped();
    // The loader checks only that the file exists; any file of config/ serves.
    doc["camera"] = {{"source", "mcap"}, {"file", "system.sim.json"}};
    const CameraConfig c = parse_system_config(doc, kPath).camera;
    CHECK(c.file == kPath.parent_path() / "system.sim.json");
    CHECK(c.speed == "recorded");
    doc["camera"] = {{"source", "mcap"},
                     {"file", default_system_config_path(shipped_config_dir()).string()},
                     {"speed", "full"},
                     {"max_skew_s", 0.05}};
    const CameraConfig full = parse_system_config(doc, kPath).camera;
    CHECK(full.file == default_system_config_path(shipped_config_dir()));
    CHECK(full.speed == "full");
    CHECK(full.max_skew_s == 0.05);
  }
  SECTION("mcap: bad values name the field") {
    const auto field = [](const nlohmann::json& camera) {
      nlohmann::json doc = shipped();
      doc["camera"] = camera;
      return field_of_error(doc);
    };
    CHECK(field({{"source", "mcap"}}) == "/camera/file");
    CHECK(field({{"source", "mcap"}, {"file", ""}}) == "/camera/file");
    CHECK(field({{"source", "mcap"}, {"file", "no_such_recording.mcap"}}) == "/camera/file");
    CHECK(field({{"source", "mcap"}, {"file", "robot"}}) == "/camera/file");  // a directory
    CHECK(field({{"source", "mcap"}, {"file", "system.sim.json"}, {"speed", "fast"}}) ==
          "/camera/speed");
    CHECK(field({{"source", "mcap"}, {"file", "system.sim.json"}, {"left", "l.avi"}}) ==
          "/camera/left");
    CHECK(field({{"source", "mcap"}, {"file", "system.sim.json"}, {"frame_rate_hz", 5}}) ==
          "/camera/frame_rate_hz");
    CHECK(field({{"source", "video"}, {"left", "l"}, {"right", "r"}, {"file", "x.mcap"}}) ==
          "/camera/file");
    CHECK(field({{"speed", "full"}}) == "/camera/speed");
  }
  SECTION("bad values name the field") {
    const auto field = [](const nlohmann::json& camera) {
      nlohmann::json doc = shipped();
      doc["camera"] = camera;
      return field_of_error(doc);
    };
    CHECK(field({{"source", "webcam"}}) == "/camera/source");
    CHECK(field({{"source", "video"}, {"right", "r.avi"}}) == "/camera/left");
    CHECK(field({{"source", "video"}, {"left", "l.avi"}}) == "/camera/right");
    CHECK(field({{"source", "video"}, {"left", ""}, {"right", "r.avi"}}) == "/camera/left");
    CHECK(field({{"source", "sim"}, {"left", "l.avi"}}) == "/camera/left");
    CHECK(field({{"source", "video"},
                 {"left", "l.avi"},
                 {"layout", "side_by_side"},
                 {"right", "r.avi"}}) == "/camera/right");
    CHECK(
        field({{"source", "images"}, {"left", "l"}, {"right", "r"}, {"layout", "side_by_side"}}) ==
        "/camera/layout");
    CHECK(field({{"source", "video"}, {"left", "l"}, {"right", "r"}, {"max_skew_s", -1}}) ==
          "/camera/max_skew_s");
    CHECK(field({{"source", "video"}, {"left", "l"}, {"right", "r"}, {"fps", 25}}) ==
          "/camera/fps");
    CHECK(field({{"with_sim_robot", true}}) == "/camera/with_sim_robot");
    CHECK(field({{"source", "video"},
                 {"left", "l"},
                 {"right", "r"},
                 {"sim", {{"renderer", "sim/renderer.json"}}}}) == "/camera/sim");
    CHECK(field({{"sim", {{"renderer", "nope.json"}}}}) == "/camera/sim/renderer");
  }
}

TEST_CASE("system config: server.allowed_origins are exact browser origins", "[app][config]") {
  SECTION("absent: none") { CHECK(parse_system_config(shipped(), kPath).allowed_origins.empty()); }
  SECTION("origins as browsers send them load") {
    nlohmann::json doc = shipped();
    doc["server"]["allowed_origins"] = {"https://app.foxglove.dev", "http://localhost:5173",
                                        "http://[::1]:8080", "http://10.0.0.7:3000"};
    CHECK(parse_system_config(doc, kPath).allowed_origins ==
          std::vector<std::string>{"https://app.foxglove.dev", "http://localhost:5173",
                                   "http://[::1]:8080", "http://10.0.0.7:3000"});
  }
  SECTION("anything a browser never sends names the entry") {
    const auto field = [](const nlohmann::json& origins) {
      nlohmann::json doc = shipped();
      doc["server"]["allowed_origins"] = origins;
      return field_of_error(doc);
    };
    CHECK(field("https://app.foxglove.dev") == "/server/allowed_origins");
    CHECK(field({"https://app.foxglove.dev", 7}) == "/server/allowed_origins/1");
    CHECK(field({"https://app.foxglove.dev/"}) == "/server/allowed_origins/0");
    CHECK(field({"https://app.foxglove.dev/panel"}) == "/server/allowed_origins/0");
    CHECK(field({"https://*.foxglove.dev"}) == "/server/allowed_origins/0");
    CHECK(field({"*"}) == "/server/allowed_origins/0");
    CHECK(field({"null"}) == "/server/allowed_origins/0");
    CHECK(field({"app.foxglove.dev"}) == "/server/allowed_origins/0");
    CHECK(field({"ws://app.foxglove.dev"}) == "/server/allowed_origins/0");
    CHECK(field({"https://App.Foxglove.dev"}) == "/server/allowed_origins/0");
    CHECK(field({"http://localhost:0"}) == "/server/allowed_origins/0");
    CHECK(field({"http://localhost:65536"}) == "/server/allowed_origins/0");
    CHECK(field({"http://localhost:"}) == "/server/allowed_origins/0");
    CHECK(field({"https://"}) == "/server/allowed_origins/0");
  }
  SECTION("the message says what is wrong") {
    nlohmann::json doc = shipped();
    doc["server"]["allowed_origins"] = {"https://app.foxglove.dev/"};
    try {
      (void)parse_system_config(doc, kPath);
      FAIL("accepted a trailing slash");
    } catch (const ConfigError& e) {
      CHECK_THAT(e.what(), Catch::Contains("trailing '/'"));
      CHECK_THAT(e.what(), Catch::Contains("https://app.foxglove.dev/"));
    }
  }
}
