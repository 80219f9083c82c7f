#include <catch2/catch.hpp>

#include "core/config.h"
#include "support/shipped_config.h"
#include "vision/vision_config.h"

namespace needlepick {
namespace {

std::string error_field(const nlohmann::json& doc) {
  try {
    parse_vision_config(doc, "test.json");
  } catch (const ConfigError& e) {
    return e.field();
  }
  return "<no error>";
}

}  // namespace

TEST_CASE("the shipped vision config loads and equals the documented defaults",
          "[vision][config]") {
  const VisionConfig shipped = load_vision_config(default_vision_config_path(shipped_config_dir()));
  nlohmann::json a = to_json(shipped);
  nlohmann::json b = to_json(VisionConfig{});
  CHECK(a == b);
  // to_json and parse round trip.
  const VisionConfig back = parse_vision_config(a, "roundtrip");
  CHECK(to_json(back) == a);
  // A header alone is valid: every section defaults.
  const VisionConfig minimal = parse_vision_config(
      {{"$schema", "../schemas/vision.schema.json"}, {"version", 1}}, "minimal.json");
  CHECK(to_json(minimal) == b);
}

TEST_CASE("bad vision config fields are rejected by name", "[vision][config]") {
  nlohmann::json doc = to_json(VisionConfig{});
  SECTION("unknown field") {
    doc["detector"]["hue_mni_deg"] = 10.0;
    CHECK(error_field(doc) == "/detector/hue_mni_deg");
  }
  SECTION("out of range") {
    doc["triangulator"]["max_depth_m"] = -1.0;
    CHECK(error_field(doc) == "/triangulator/max_depth_m");
    doc = to_json(VisionConfig{});
    doc["tracker"]["initialisation"] = "magic";
    CHECK(error_field(doc) == "/tracker/initialisation");
    doc = to_json(VisionConfig{});
    doc["estimator"]["rotation_walk_rad_per_sqrt_s"] = 0.0;
    CHECK(error_field(doc) == "/estimator/rotation_walk_rad_per_sqrt_s");
    doc = to_json(VisionConfig{});
    doc["estimator"]["position_walk_m_per_sqrt_s"] = "fast";
    CHECK(error_field(doc) == "/estimator/position_walk_m_per_sqrt_s");
    doc = to_json(VisionConfig{});
    doc["estimator"]["doubtful_fit_residual_m"] = 0.002;  // above max_fit_residual_m
    CHECK(error_field(doc) == "/estimator/doubtful_fit_residual_m");
  }
  SECTION("symmetric markers") {
    doc["needle"]["marker_arc_fractions"] = {0.15, 0.5, 0.85};
    CHECK(error_field(doc) == "/needle/marker_arc_fractions");
  }
  SECTION("wrong version") {
    doc["version"] = 2;
    CHECK(error_field(doc) == "/version");
  }
  SECTION("inverted ranges") {
    doc["detector"]["hue_min_deg"] = 170.0;
    CHECK(error_field(doc) == "/detector/hue_max_deg");
  }
}

TEST_CASE("stereo source config is read with paths relative to the config", "[vision][config]") {
  const nlohmann::json doc = {
      {"kind", "image_sequence"},
      {"image_sequence", {{"directory", "frames"}, {"frame_rate_hz", 30.0}}}};
  ConfigReader r(doc, "system.json", "/camera");
  const StereoSourceConfig c = parse_stereo_source_config(r, "/data/run1");
  r.finish();
  CHECK(c.kind == "image_sequence");
  CHECK(c.image_sequence.directory == std::filesystem::path("/data/run1/frames"));
  CHECK(c.image_sequence.frame_rate_hz == 30.0);
  CHECK(c.image_sequence.left_pattern == "left_%06d.png");

  const nlohmann::json bad = {{"kind", "video"}, {"video", {{"left", "a.avi"}}}};
  ConfigReader rb(bad, "system.json", "/camera");
  try {
    parse_stereo_source_config(rb, "/");
    FAIL("expected a ConfigError");
  } catch (const ConfigError& e) {
    CHECK(e.field() == "/camera/video/right");
  }
}

}  // namespace needlepick
