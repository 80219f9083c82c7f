#include "vision/tool_marker_observer.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <functional>
#include <limits>
#include <string>

#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "support/shipped_config.h"
#include "unit/firmware_sim/render_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_world;

namespace {

constexpr double kMm = 1e-3;

// The default hue band starts at 195 deg, but where the renderer's specular highlight clips
// the band's blue channel its hue falls to 186-190 deg: the mask splits along the highlight and
// the largest half is taken, 2 mm off. 180 deg (cyan, where a clipped blue ends) keeps the band
// whole and is still far from the needle's green (about 122 deg).
ToolMarkerConfig band_config() {
  ToolMarkerConfig c;
  c.hue_min_deg = 180.0;
  return c;
}

// The shipped simulation: scene.json (assistant holding still), renderer.json with its noise and
// blur, and the true camera of sim_endoscope.yaml, which the observer also uses (the test is of
// the observer, not of calibration errors).
struct Bench {
  SyntheticSourceConfig source = load_synthetic_source_config(
      default_renderer_config_path(shipped_config_dir()), shipped_config_dir());
  Scene scene{still_config(), 1};
  StereoRig rig = StereoRig::load(source.camera_calibration);
  Triangulator triangulator{rig};
  StereoRenderer renderer{scene.config(), rig, source.renderer, 1};
  cv::Mat left, right;
  RenderTruth truth;

  static SceneConfig still_config() {
    SceneConfig c = load_scene_config(default_scene_config_path(shipped_config_dir()));
    c.assistant.script = MotionScript::kHold;
    c.assistant.tremor.enabled = false;
    return c;
  }

  // The instrument coming down from the RCM with its jaw tip `height_m` above the needle's
  // middle marker (along z_W), moved by `offset_W`.
  InstrumentInView instrument_above_needle(double height_m, const Vector3& offset_W) const {
    const Pose X_EW = scene.X_WE().inverse();
    const Vector3 p_W_tip = scene.marker_centres_W()[1] + Vector3(0.0, 0.0, height_m) + offset_W;
    const Vector3 p_E_tip = X_EW * p_W_tip;
    const Vector3 p_E_rcm = X_EW * scene.X_RW().inverse().translation();
    const Vector3 dir = (p_E_tip - p_E_rcm).normalized();
    const double jaw_length = scene.config().instrument.jaw.length_m;
    InstrumentInView inst = sim_world::testing::instrument_along(
        p_E_tip - (0.0091 + jaw_length) * dir, dir, 0.5, jaw_length);
    inst.p_E_rcm = p_E_rcm;
    return inst;
  }

  // The scene with the instrument at that pose, rendered as frame `frame`.
  void render_instrument(double height_m, const Vector3& offset_W, std::int64_t frame = 0) {
    RenderState state = render_state(scene);
    state.instrument = instrument_above_needle(height_m, offset_W);
    renderer.render(state, frame, left, right, truth);
  }
};

// Horizontal directions in W: towards the camera (which sits at +x +y of the needle) and across.
const Vector3 kTowardCamera_W = Vector3(1.0, 1.0, 0.0).normalized();
const Vector3 kAcross_W = Vector3(-1.0, 1.0, 0.0).normalized();

}  // namespace

TEST_CASE("The tool band is found and triangulated near its true centre", "[vision][tool_marker]") {
  // Jaw tip 3-10 mm above the needle, nearer and further than it: higher than about 11 mm the
  // band leaves the top of the image of the shipped camera.
  const double height_m = GENERATE(3.0 * kMm, 6.0 * kMm, 10.0 * kMm);
  const Vector3 offset_W =
      GENERATE(Vector3(0.0, 0.0, 0.0), Vector3(-0.010 * kTowardCamera_W - 0.008 * kAcross_W),
               Vector3(0.020 * kTowardCamera_W + 0.008 * kAcross_W));
  // The prediction's error in E (kinematics and calibration a few mm off); the 6 mm one puts
  // the band across the edge of the search window.
  const Vector3 prediction_error_E =
      GENERATE(Vector3(0.0, 0.0, 0.0), Vector3(0.003, -0.002, 0.0), Vector3(-0.002, 0.002, 0.004),
               Vector3(0.0, 0.006, 0.0));
  Bench bench;
  ToolMarkerObserver observer(bench.rig, bench.triangulator, band_config());
  bench.render_instrument(height_m, offset_W);
  INFO("height " << height_m / kMm << " mm, offset " << offset_W.transpose() / kMm
                 << " mm, prediction error " << prediction_error_E.transpose() / kMm << " mm");
  for (const Eye eye : {Eye::kLeft, Eye::kRight}) {
    REQUIRE(bench.truth.eye(eye).tool_marker_visibility == 1.0);
  }

  const Vector3& p_E_true = bench.truth.p_E_tool_marker;
  const ToolMarkerObservation o =
      observer.observe(bench.left, bench.right, p_E_true + prediction_error_E);
  // With a 5.5 mm baseline, 0.1 px of disparity is 0.2 mm of depth at 7 cm: the error along
  // the line of sight is several times the error across it.
  const Vector3 error = o.p_E - p_E_true;
  const Vector3 ray = p_E_true.normalized();
  const double along_ray_m = std::abs(error.dot(ray));
  const double across_ray_m = (error - error.dot(ray) * ray).norm();
  INFO("rejection '" << o.rejection << "', epipolar " << o.epipolar_px << " px, areas "
                     << o.left_area_px << " / " << o.right_area_px << " px², error "
                     << error.norm() / kMm << " mm (" << along_ray_m / kMm << " along the ray, "
                     << across_ray_m / kMm << " across)");
  // A band whose image reaches to within a pixel or two of the image's edge (the JPEG's
  // chroma bleeds a pixel) is refused as cut by the edge, by design: its centroid would be
  // biased. Only a band well inside the image must be found.
  const auto edge_distance_px = [&](Eye eye) {
    const cv::Point2d p = bench.truth.eye(eye).tool_marker_px;
    return std::min({p.x, p.y, bench.left.cols - 1.0 - p.x, bench.left.rows - 1.0 - p.y});
  };
  const std::string rejection(o.rejection);
  if (!o.found && (rejection == "not_seen_left" || rejection == "not_seen_right")) {
    const Eye eye = rejection == "not_seen_left" ? Eye::kLeft : Eye::kRight;
    const double area = eye == Eye::kLeft ? o.left_area_px : o.right_area_px;
    INFO("band centre " << edge_distance_px(eye) << " px from the image edge");
    CHECK(edge_distance_px(eye) < std::sqrt(area));
    return;
  }
  REQUIRE(o.found);
  CHECK(std::string(o.rejection).empty());
  CHECK(o.epipolar_px <= observer.config().max_epipolar_px);
  CHECK(o.left_area_px >= observer.config().min_area_px);
  CHECK(o.right_area_px >= observer.config().min_area_px);
  CHECK(cv::norm(o.left_px - bench.truth.eye(Eye::kLeft).tool_marker_px) < 1.5);
  CHECK(cv::norm(o.right_px - bench.truth.eye(Eye::kRight).tool_marker_px) < 1.5);
  CHECK(across_ray_m < 0.2 * kMm);
  CHECK(along_ray_m < 1.2 * kMm);
}

TEST_CASE("No band, no detection", "[vision][tool_marker]") {
  Bench bench;
  ToolMarkerObserver observer(bench.rig, bench.triangulator, band_config());
  bench.render_instrument(6.0 * kMm, Vector3::Zero());
  const Vector3 p_E_band = bench.truth.p_E_tool_marker;
  REQUIRE(observer.observe(bench.left, bench.right, p_E_band).found);

  SECTION("the instrument absent") {
    RenderState state = render_state(bench.scene);
    state.instrument.reset();
    bench.renderer.render(state, 1, bench.left, bench.right, bench.truth);
    const ToolMarkerObservation o = observer.observe(bench.left, bench.right, p_E_band);
    CHECK_FALSE(o.found);
    CHECK(std::string(o.rejection) == "not_seen_left");
    CHECK(o.p_E.isZero());
    SECTION("nor are the needle's green markers taken for it") {
      for (const Vector3& p_E_marker : bench.truth.p_E_markers) {
        CHECK_FALSE(observer.observe(bench.left, bench.right, p_E_marker).found);
      }
    }
  }
  SECTION("the instrument drawn without its band") {
    RendererConfig config = bench.source.renderer;
    config.appearance.tool_marker = false;
    bench.renderer.set_config(config);
    bench.render_instrument(6.0 * kMm, Vector3::Zero(), 1);
    const ToolMarkerObservation o = observer.observe(bench.left, bench.right, p_E_band);
    CHECK_FALSE(o.found);
    CHECK(std::string(o.rejection) == "not_seen_left");
  }
  SECTION("a band cut by the image's edge is not measured") {
    // 15 mm up, a fifth of the band is left in view; its centroid would be 2 mm off.
    bench.render_instrument(15.0 * kMm, Vector3::Zero(), 1);
    REQUIRE(bench.truth.eye(Eye::kLeft).tool_marker_visibility > 0.0);
    REQUIRE(bench.truth.eye(Eye::kLeft).tool_marker_visibility < 0.5);
    const ToolMarkerObservation o =
        observer.observe(bench.left, bench.right, bench.truth.p_E_tool_marker);
    CHECK_FALSE(o.found);
    CHECK(std::string(o.rejection) == "not_seen_left");
  }
  SECTION("an empty scene never yields a detection, wherever the prediction") {
    bench.renderer.render(RenderState{}, 1, bench.left, bench.right, bench.truth);
    for (int i = -3; i <= 3; ++i) {
      for (int j = -2; j <= 2; ++j) {
        for (const double z : {0.04, 0.07, 0.1}) {
          const Vector3 p_E(0.01 * i, 0.01 * j, z);
          INFO("prediction " << p_E.transpose());
          const ToolMarkerObservation o = observer.observe(bench.left, bench.right, p_E);
          CHECK_FALSE(o.found);
          CHECK_FALSE(std::string(o.rejection).empty());
        }
      }
    }
  }
}

TEST_CASE("Unusable inputs give found = false without throwing", "[vision][tool_marker]") {
  Bench bench;
  ToolMarkerObserver observer(bench.rig, bench.triangulator, band_config());
  bench.render_instrument(6.0 * kMm, Vector3::Zero());
  const Vector3 p_E_band = bench.truth.p_E_tool_marker;
  REQUIRE(observer.observe(bench.left, bench.right, p_E_band).found);

  SECTION("a prediction outside the image") {
    const ToolMarkerObservation o =
        observer.observe(bench.left, bench.right, Vector3(0.2, 0.0, 0.05));
    CHECK_FALSE(o.found);
    CHECK(std::string(o.rejection) == "outside_image");
  }
  SECTION("a prediction behind the camera") {
    const ToolMarkerObservation o = observer.observe(bench.left, bench.right, -p_E_band);
    CHECK_FALSE(o.found);
    CHECK(std::string(o.rejection) == "outside_image");
  }
  SECTION("a non-finite prediction") {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const double inf = std::numeric_limits<double>::infinity();
    for (const Vector3& p : {Vector3(nan, 0.0, 0.08), Vector3(0.0, inf, 0.08)}) {
      ToolMarkerObservation o;
      CHECK_NOTHROW(o = observer.observe(bench.left, bench.right, p));
      CHECK_FALSE(o.found);
      CHECK_FALSE(std::string(o.rejection).empty());
    }
  }
  SECTION("images of the wrong type or size") {
    cv::Mat grey;
    cv::cvtColor(bench.left, grey, cv::COLOR_BGR2GRAY);
    cv::Mat small;
    cv::resize(bench.right, small, cv::Size(), 0.5, 0.5);
    const cv::Mat empty;
    for (const auto& [l, r] :
         {std::pair{grey, bench.right}, std::pair{bench.left, small}, std::pair{empty, empty}}) {
      ToolMarkerObservation o;
      CHECK_NOTHROW(o = observer.observe(l, r, p_E_band));
      CHECK_FALSE(o.found);
      CHECK_FALSE(std::string(o.rejection).empty());
    }
  }
  SECTION("a prediction further than the gate from the band") {
    ToolMarkerConfig config = band_config();
    config.max_prediction_error_m = 0.002;
    ToolMarkerObserver strict(bench.rig, bench.triangulator, config);
    const ToolMarkerObservation o =
        strict.observe(bench.left, bench.right, p_E_band + Vector3(0.003, 0.0, 0.0));
    CHECK_FALSE(o.found);
    CHECK(std::string(o.rejection) == "far_from_prediction");
    CHECK(o.p_E.isZero());
  }
}

TEST_CASE("validate names the bad field", "[vision][tool_marker]") {
  struct Bad {
    std::function<void(ToolMarkerConfig&)> spoil;
    const char* field;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Bad bad = GENERATE_COPY(
      Bad{[](ToolMarkerConfig& c) { c.hue_min_deg = -1.0; }, "hue_min_deg"},
      Bad{[](ToolMarkerConfig& c) { c.hue_max_deg = 361.0; }, "hue_max_deg"},
      Bad{[](ToolMarkerConfig& c) { c.hue_min_deg = c.hue_max_deg; }, "hue_min_deg"},
      Bad{[=](ToolMarkerConfig& c) { c.hue_max_deg = nan; }, "hue_max_deg"},
      Bad{[](ToolMarkerConfig& c) { c.saturation_min = -0.1; }, "saturation_min"},
      Bad{[](ToolMarkerConfig& c) { c.saturation_min = 1.1; }, "saturation_min"},
      Bad{[](ToolMarkerConfig& c) { c.value_min = -0.1; }, "value_min"},
      Bad{[](ToolMarkerConfig& c) { c.value_min = 1.5; }, "value_min"},
      Bad{[](ToolMarkerConfig& c) { c.search_half_px = 3.0; }, "search_half_px"},
      Bad{[=](ToolMarkerConfig& c) { c.search_half_px = nan; }, "search_half_px"},
      Bad{[](ToolMarkerConfig& c) { c.min_area_px = 0.0; }, "min_area_px"},
      Bad{[](ToolMarkerConfig& c) { c.max_area_px = c.min_area_px; }, "max_area_px"},
      Bad{[](ToolMarkerConfig& c) { c.max_epipolar_px = 0.0; }, "max_epipolar_px"},
      Bad{[=](ToolMarkerConfig& c) { c.max_epipolar_px = nan; }, "max_epipolar_px"},
      Bad{[](ToolMarkerConfig& c) { c.max_prediction_error_m = -0.01; }, "max_prediction_error_m"});
  ToolMarkerConfig config;
  CHECK_NOTHROW(validate(config));
  bad.spoil(config);
  INFO("field " << bad.field);
  CHECK_THROWS_AS(validate(config), std::invalid_argument);
  CHECK_THROWS_WITH(validate(config), Catch::Contains(std::string("tool marker: ")) &&
                                          Catch::Contains(std::string(bad.field)));

  SECTION("and the constructor validates") {
    const StereoRig rig = sim_world::testing::shipped_rig();
    const Triangulator triangulator(rig);
    CHECK_THROWS_AS(ToolMarkerObserver(rig, triangulator, config), std::invalid_argument);
  }
}
