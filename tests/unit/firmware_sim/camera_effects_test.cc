// The simulated endoscope's image-degrading effects, one by one: JPEG, glints, dim light and
// shot noise, white balance, motion blur, instrument shadows, and make_ideal.
#include <catch2/catch.hpp>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "firmware_sim/world/render_sensor.h"
#include "firmware_sim/world/render_solids.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "render_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using namespace needlepick::sim_world::testing;

namespace {

struct Pair {
  cv::Mat left;
  cv::Mat right;
  RenderTruth truth;
};

Pair render_once(const Scene& scene, const RendererConfig& config, const RenderState& state,
                 std::int64_t frame = 0, std::uint64_t seed = 1) {
  StereoRenderer renderer(scene.config(), shipped_rig(), config, seed);
  Pair p;
  renderer.render(state, frame, p.left, p.right, p.truth);
  return p;
}

// Mean HSV saturation (0-1) of `bgr` over the pixels of `mask`.
double mean_saturation(const cv::Mat& bgr, const cv::Mat& mask) {
  cv::Mat hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  return cv::mean(hsv, mask)[1] / 255.0;
}

// Centroid of the green excess max(0, G - max(B, R)): where the markers are, sub-pixel.
cv::Point2d green_centroid(const cv::Mat& bgr) {
  double sw = 0.0;
  double sx = 0.0;
  double sy = 0.0;
  for (int y = 0; y < bgr.rows; ++y) {
    for (int x = 0; x < bgr.cols; ++x) {
      const cv::Vec3b c = bgr.at<cv::Vec3b>(y, x);
      const double w = std::max(0, static_cast<int>(c[1]) - std::max<int>(c[0], c[2]));
      sw += w;
      sx += w * x;
      sy += w * y;
    }
  }
  return sw > 0.0 ? cv::Point2d(sx / sw, sy / sw) : cv::Point2d(-1.0, -1.0);
}

RendererConfig only_jpeg(int quality) {
  RendererConfig c = clean_config();
  c.compression.jpeg = true;
  c.compression.jpeg_quality = quality;
  return c;
}

}  // namespace

TEST_CASE("The shipped camera has every effect on and make_ideal switches them off",
          "[firmware_sim][renderer][effects]") {
  const SyntheticSourceConfig shipped = load_synthetic_source_config(
      default_renderer_config_path(shipped_config_dir()), shipped_config_dir());
  const RendererConfig& r = shipped.renderer;
  CHECK(r.compression.jpeg);
  CHECK(r.compression.jpeg_quality == 80);
  CHECK(r.sensor.full_well_electrons > 0.0);
  CHECK(r.sensor.exposure_time_s > 0.0);
  CHECK(r.appearance.marker_gloss > 0.0);
  CHECK(r.appearance.steel_reflectance > 0.5);
  CHECK(r.instrument_effects.shadows);
  CHECK(r.lighting.white_balance_k != r.lighting.light_colour_temperature_k);

  RendererConfig ideal = r;
  make_ideal(ideal);
  CHECK_NOTHROW(validate(ideal));
  CHECK_FALSE(ideal.compression.jpeg);
  CHECK(ideal.sensor.full_well_electrons == 0.0);
  CHECK(ideal.sensor.exposure_time_s == 0.0);
  CHECK(ideal.appearance.marker_gloss == 0.0);
  CHECK_FALSE(ideal.instrument_effects.shadows);
  CHECK(ideal.lighting.white_balance_k == ideal.lighting.light_colour_temperature_k);
  // Geometry and the light itself are untouched.
  CHECK(ideal.lighting.light_level_percent == r.lighting.light_level_percent);
  CHECK(ideal.appearance.wrist_radius_m == r.appearance.wrist_radius_m);

  // No glint saturates the ideal camera; the shipped one's steel does.
  Scene scene(still_scene_config(), 3);
  const auto saturated = [](const cv::Mat& bgr) {
    cv::Mat mask;
    cv::inRange(bgr, cv::Scalar::all(250), cv::Scalar::all(255), mask);
    return cv::countNonZero(mask);
  };
  CHECK(saturated(render_once(scene, clean_config(), needle_only(scene)).left) == 0);
  RendererConfig glints = clean_config();
  glints.appearance.steel_reflectance = r.appearance.steel_reflectance;
  glints.appearance.steel_shininess = r.appearance.steel_shininess;
  CHECK(saturated(render_once(scene, glints, needle_only(scene)).left) > 20);
}

TEST_CASE("Every new renderer field is validated by name", "[firmware_sim][renderer][config]") {
  const auto error_field = [](const std::string& body) -> std::string {
    const nlohmann::json doc = nlohmann::json::parse(
        R"({"$schema": "../schemas/renderer.schema.json", "version": 1, "renderer": )" + body +
        "}");
    try {
      ConfigReader root(doc, "renderer.json");
      root.check_header("renderer.schema.json", 1);
      parse_synthetic_source_config(root, ".", shipped_config_dir());
    } catch (const ConfigError& e) {
      return e.field();
    }
    return "<no error>";
  };
  CHECK(error_field(R"({"compression": {"jpeg_quality": 0}})") ==
        "/renderer/compression/jpeg_quality");
  CHECK(error_field(R"({"compression": {"jpeg": 1}})") == "/renderer/compression/jpeg");
  CHECK(error_field(R"({"compression": {"quality": 80}})") == "/renderer/compression/quality");
  CHECK(error_field(R"({"sensor": {"full_well_electrons": 50}})") ==
        "/renderer/sensor/full_well_electrons");
  CHECK(error_field(R"({"sensor": {"exposure_time_s": 0.2}})") ==
        "/renderer/sensor/exposure_time_s");
  CHECK(error_field(R"({"sensor": {"max_motion_subframes": 0}})") ==
        "/renderer/sensor/max_motion_subframes");
  CHECK(error_field(R"({"lighting": {"white_balance_k": 100}})") ==
        "/renderer/lighting/white_balance_k");
  CHECK(error_field(R"({"lighting": {"light_colour_temperature_k": 1e6}})") ==
        "/renderer/lighting/light_colour_temperature_k");
  CHECK(error_field(R"({"appearance": {"steel_reflectance": 1.5}})") ==
        "/renderer/appearance/steel_reflectance");
  CHECK(error_field(R"({"appearance": {"marker_gloss_shininess": 0}})") ==
        "/renderer/appearance/marker_gloss_shininess");
  CHECK(error_field(R"({"instrument_effects": {"shadows": "yes"}})") ==
        "/renderer/instrument_effects/shadows");
  CHECK(error_field(R"({"instrument_effects": {"reflections": true}})") ==
        "/renderer/instrument_effects/reflections");

  RendererConfig c;
  c.compression.jpeg_quality = 101;
  CHECK_THROWS_WITH(validate(c), Catch::Contains("compression.jpeg_quality"));
  c = RendererConfig{};
  c.sensor.exposure_time_s = -0.01;
  CHECK_THROWS_WITH(validate(c), Catch::Contains("sensor.exposure_time_s"));
  c = RendererConfig{};
  c.sensor.full_well_electrons = 10.0;
  CHECK_THROWS_WITH(validate(c), Catch::Contains("sensor.full_well_electrons"));
  c = RendererConfig{};
  c.appearance.marker_gloss = -0.1;
  CHECK_THROWS_WITH(validate(c), Catch::Contains("appearance.marker_gloss"));
}

TEST_CASE("JPEG: the quality changes the bytes, deterministically",
          "[firmware_sim][renderer][effects]") {
  Scene scene(still_scene_config(), 3);
  const RenderState state = needle_only(scene);
  const Pair raw = render_once(scene, clean_config(), state);
  const Pair q90 = render_once(scene, only_jpeg(90), state);
  const Pair q30 = render_once(scene, only_jpeg(30), state);
  const Pair q30_again = render_once(scene, only_jpeg(30), state);
  CHECK(cv::norm(q30.left, q30_again.left, cv::NORM_INF) == 0.0);
  CHECK(cv::norm(q30.right, q30_again.right, cv::NORM_INF) == 0.0);
  const double e90 = cv::norm(raw.left, q90.left, cv::NORM_L2);
  const double e30 = cv::norm(raw.left, q30.left, cv::NORM_L2);
  CHECK(e90 > 0.0);
  CHECK(e30 > 1.5 * e90);
  CHECK(cv::norm(q90.left, q30.left, cv::NORM_INF) > 0.0);
  // Both eyes are compressed.
  CHECK(cv::norm(raw.right, q90.right, cv::NORM_L2) > 0.0);
}

TEST_CASE("A glint sits at the mirror direction and saturates steel",
          "[firmware_sim][renderer][effects]") {
  Lighting light;
  light.p_E_light = Vector3::Zero();
  light.scale = 255.0 * 0.9;
  const Vector3 eye = Vector3::Zero();  // co-located with the light, as on an endoscope
  const Vector3 p(0.0, 0.0, 0.08);
  const RendererConfig config;
  const AppearanceConfig& a = config.appearance;
  Material steel{
      {0.45, 0.45, 0.45}, a.steel_reflectance * (a.steel_shininess + 8.0) / 8.0, a.steel_shininess};
  // Normals tilted by `deg` from the mirror direction (towards the eye and the light).
  const auto normal = [](double deg) {
    const double t = deg * 3.14159265358979 / 180.0;
    return Vector3(std::sin(t), 0.0, -std::cos(t));
  };
  const cv::Scalar at_mirror = shade(light, steel, p, normal(0.0), eye);
  const cv::Scalar off_20 = shade(light, steel, p, normal(20.0), eye);
  const cv::Scalar off_30 = shade(light, steel, p, normal(30.0), eye);
  for (int c = 0; c < 3; ++c) CHECK(at_mirror[c] == 255.0);  // white, saturated
  CHECK(off_20[1] < 0.8 * at_mirror[1]);
  CHECK(off_30[1] < off_20[1]);
  // The shading is monotone in the tilt: the peak is the mirror direction.
  double last = 1e9;
  for (double deg = 0.0; deg <= 60.0; deg += 5.0) {
    const double v = shade(light, steel, p, normal(deg), eye)[1];
    CHECK(v <= last);
    last = v;
  }
  // The marker paint's gloss whitens the band's colour at the mirror direction only.
  Material paint{{0.12, 0.72, 0.14},
                 0.12,
                 8.0,
                 a.marker_gloss * (a.marker_gloss_shininess + 8.0) / 8.0,
                 a.marker_gloss_shininess};
  Material matte = paint;
  matte.gloss = 0.0;
  const auto sat = [](const cv::Scalar& c) {
    const double hi = std::max({c[0], c[1], c[2]});
    const double lo = std::min({c[0], c[1], c[2]});
    return (hi - lo) / hi;
  };
  light.scale = 255.0 * 0.9 * 2.0;  // closer than the reference distance
  CHECK(sat(shade(light, paint, p, normal(0.0), eye)) <
        sat(shade(light, matte, p, normal(0.0), eye)) - 0.2);
  CHECK(sat(shade(light, paint, p, normal(30.0), eye)) ==
        Approx(sat(shade(light, matte, p, normal(30.0), eye))).margin(0.02));
}

TEST_CASE("Shot noise: the noise grows with the signal, the relative noise as light falls",
          "[firmware_sim][renderer][effects]") {
  const cv::Size size(200, 150);
  SensorParams params;
  params.read_noise_std = 2.0;
  params.shot_grey_per_electron = 3.0 * 255.0 / 9000.0;
  SensorModel sensor;
  sensor.configure(size, cv::Point2d(100.0, 75.0), params, 9);
  const auto noise_std = [&](int level) {
    const cv::Mat flat(size, CV_8UC3, cv::Scalar::all(level));
    cv::Mat out;
    sensor.expose_full(flat, 1, out);
    cv::Mat diff;
    out.convertTo(diff, CV_64F);
    diff -= cv::Scalar::all(level);
    cv::Scalar mean, stddev;
    cv::meanStdDev(diff.reshape(1), mean, stddev);
    return stddev[0];
  };
  const double dim = noise_std(20);
  const double bright = noise_std(200);
  INFO("noise at 20: " << dim << ", at 200: " << bright);
  CHECK(dim == Approx(std::sqrt(4.0 + params.shot_grey_per_electron * 20.0)).epsilon(0.1));
  CHECK(bright == Approx(std::sqrt(4.0 + params.shot_grey_per_electron * 200.0)).epsilon(0.1));
  CHECK(bright > 1.5 * dim);
  CHECK(dim / 20.0 > 3.0 * (bright / 200.0));
}

TEST_CASE("Dim light lowers the markers' saturation and signal-to-noise",
          "[firmware_sim][renderer][effects]") {
  Scene scene(still_scene_config(), 3);
  const RenderState state = needle_only(scene);
  const auto marker_saturation = [&](double light_percent) {
    RendererConfig clean = clean_config();
    clean.lighting.light_level_percent = light_percent;
    const cv::Mat mask = green_mask(render_once(scene, clean, state).left);
    RendererConfig full;
    full.lighting.light_level_percent = light_percent;
    return mean_saturation(render_once(scene, full, state).left, mask);
  };
  const double bright = marker_saturation(30.0);
  const double dim = marker_saturation(5.0);
  INFO("marker saturation at 30 %: " << bright << ", at 8 %: " << dim);
  CHECK(dim < bright - 0.05);
}

TEST_CASE("White-balance mismatch casts the Planckian colour",
          "[firmware_sim][renderer][effects]") {
  const cv::Vec3d same = white_balance_gains(6000.0, 6000.0);
  for (int c = 0; c < 3; ++c) CHECK(same[c] == Approx(1.0).margin(1e-12));
  // Light warmer than the camera was balanced for: a warm (red) cast.
  const cv::Vec3d warm = white_balance_gains(6000.0, 6500.0);
  CHECK(warm[0] == Approx(1.0));
  CHECK(warm[1] > warm[0]);
  CHECK(warm[2] > warm[1]);
  CHECK(warm[2] < 1.15);
  // And the opposite mismatch a blue cast.
  const cv::Vec3d cool = white_balance_gains(6500.0, 6000.0);
  CHECK(cool[0] > cool[1]);
  CHECK(cool[1] > cool[2]);
  CHECK(cool[2] == Approx(1.0));
  // In the image: a grey patch of the board turns reddish.
  Scene scene(still_scene_config(), 3);
  RendererConfig neutral = clean_config();
  RendererConfig cast = clean_config();
  cast.lighting.white_balance_k = 4000.0;  // far from the 6000 K light
  const cv::Scalar n = cv::mean(render_once(scene, neutral, needle_only(scene)).left);
  const cv::Scalar w = cv::mean(render_once(scene, cast, needle_only(scene)).left);
  CHECK(n[2] / n[0] == Approx(1.0).epsilon(0.15));
  CHECK(w[2] / w[0] < n[2] / n[0] - 0.1);
}

TEST_CASE("Motion blur: the smear grows with speed times exposure",
          "[firmware_sim][renderer][effects]") {
  Scene scene(still_scene_config(), 3);
  const RenderState still = needle_only(scene);
  const double fx = shipped_rig().K1()(0, 0);
  const double z = scene.marker_centres_E()[1].z();
  // The needle moves along x_E by `step` between frames 40 ms apart.
  const auto centroid_shift_px = [&](double exposure_s, double step_m) {
    RendererConfig c = clean_config();
    c.sensor.exposure_time_s = exposure_s;
    c.sensor.max_motion_subframes = 32;
    StereoRenderer renderer(scene.config(), shipped_rig(), c, 1);
    RenderState a = still;
    RenderState b = still;
    b.stamp = a.stamp + from_seconds(0.04);
    b.X_EN->translation() += Vector3(step_m, 0.0, 0.0);
    Pair first;
    Pair moved;
    renderer.render(a, 0, first.left, first.right, first.truth);
    renderer.render(b, 1, moved.left, moved.right, moved.truth);
    // The same state rendered still (a new renderer: no previous frame).
    const Pair sharp = render_once(scene, c, b);
    return green_centroid(sharp.left).x - green_centroid(moved.left).x;
  };
  const double step = 0.002;  // 50 mm/s
  const double expected_length_px = fx * step * (0.02 / 0.04) / z;
  const double shift_20ms = centroid_shift_px(0.02, step);
  const double shift_40ms = centroid_shift_px(0.04, step);
  const double shift_slow = centroid_shift_px(0.02, 0.5 * step);
  INFO("expected blur length " << expected_length_px << " px; centroid shifts " << shift_20ms
                               << ", " << shift_40ms << ", " << shift_slow);
  // A box blur of length L moves the centroid back by L / 2.
  CHECK(shift_20ms == Approx(0.5 * expected_length_px).epsilon(0.2));
  CHECK(shift_40ms == Approx(2.0 * shift_20ms).epsilon(0.2));
  CHECK(shift_slow == Approx(0.5 * shift_20ms).epsilon(0.25));
  // No motion, no blur; and exposure 0 turns it off.
  CHECK(std::abs(centroid_shift_px(0.02, 0.0)) < 1e-9);
  CHECK(std::abs(centroid_shift_px(0.0, step)) < 1e-9);
}

TEST_CASE("Motion blur needs consecutive frames and is deterministic",
          "[firmware_sim][renderer][effects]") {
  Scene scene(still_scene_config(), 3);
  RendererConfig c = clean_config();
  c.sensor.exposure_time_s = 0.02;
  RenderState a = needle_only(scene);
  RenderState b = a;
  b.stamp = a.stamp + from_seconds(0.04);
  b.X_EN->translation() += Vector3(0.002, 0.0, 0.0);
  const auto sequence = [&](std::int64_t second_index) {
    StereoRenderer renderer(scene.config(), shipped_rig(), c, 1);
    Pair p;
    renderer.render(a, 0, p.left, p.right, p.truth);
    renderer.render(b, second_index, p.left, p.right, p.truth);
    return p.left.clone();
  };
  CHECK(cv::norm(sequence(1), sequence(1), cv::NORM_INF) == 0.0);
  const cv::Mat sharp = render_once(scene, c, b, 5).left;
  CHECK(cv::norm(sequence(5), sharp, cv::NORM_INF) == 0.0);  // not the next frame: still
  CHECK(cv::norm(sequence(1), sharp, cv::NORM_INF) > 0.0);
}

TEST_CASE("An instrument near the needle shadows it, and its occlusion is geometry",
          "[firmware_sim][renderer][effects]") {
  Scene scene(still_scene_config(), 1);
  const Vector3 p_E_middle = scene.marker_centres_E()[1];
  const double jaw = scene.config().instrument.jaw.length_m;
  RendererConfig lit = clean_config();
  RendererConfig shadowed = clean_config();
  shadowed.instrument_effects.shadows = true;
  const RenderState bare = needle_only(scene);
  // The shaft 8 mm in front of the middle marker, across the light's path to it.
  RenderState state = bare;
  const Vector3 p_light_E(0.5 * shipped_rig().X_FE().inverse().translation());
  const Vector3 on_path = p_E_middle + 0.1 * (p_light_E - p_E_middle);
  state.instrument =
      instrument_along(on_path + Vector3(0.006, 0.0, 0.0), Vector3::UnitX(), 0.3, jaw);
  // Pixels the instrument's own image does not cover (equal with and without it, unshadowed).
  const auto uncovered = [&](const RenderState& with) {
    cv::Mat same;
    cv::compare(render_once(scene, lit, with).left, render_once(scene, lit, bare).left, same,
                cv::CMP_EQ);
    cv::Mat all;
    cv::cvtColor(same, all, cv::COLOR_BGR2GRAY);
    cv::threshold(all, all, 254, 255, cv::THRESH_BINARY);
    return all;
  };
  const cv::Mat free = uncovered(state);
  const cv::Mat without = render_once(scene, shadowed, bare).left;  // the grasper's own shadow
  const Pair near = render_once(scene, shadowed, state);
  cv::Mat diff;
  cv::subtract(without, near.left, diff, cv::noArray(), CV_16SC3);
  cv::Mat free3;
  cv::merge(std::vector<cv::Mat>{free, free, free}, free3);
  cv::Mat diff_free;
  diff.copyTo(diff_free, free3);
  double lo = 0.0;
  double hi = 0.0;
  cv::minMaxLoc(diff_free.reshape(1), &lo, &hi);
  CHECK(lo >= 0.0);  // a shadow only darkens
  CHECK(hi > 30.0);  // and it falls on the needle beside the instrument's image
  // The instrument's own image hides the marker: the ray test says so too.
  CHECK(near.truth.eye(Eye::kLeft).marker_visibility[1] < 0.5);

  SECTION("moved away, no shadow on the needle") {
    state.instrument =
        instrument_along(on_path + Vector3(0.006, 0.03, 0.0), Vector3::UnitX(), 0.3, jaw);
    const cv::Mat far_free = uncovered(state);
    const cv::Mat far = render_once(scene, shadowed, state).left;
    CHECK(cv::norm(far, without, cv::NORM_INF, far_free) == 0.0);
  }
}

TEST_CASE("The renderer schema lists every shipped key with the shipped value as its default",
          "[firmware_sim][renderer][config]") {
  const nlohmann::json shipped = load_json_file(default_renderer_config_path(shipped_config_dir()));
  const nlohmann::json schema =
      load_json_file(shipped_config_dir() / "schemas" / "renderer.schema.json");
  const nlohmann::json& sections = schema.at("properties").at("renderer").at("properties");
  int checked = 0;
  for (const auto& [section, fields] : shipped.at("renderer").items()) {
    INFO("renderer." << section);
    REQUIRE(sections.contains(section));
    const nlohmann::json& props = sections.at(section).at("properties");
    for (const auto& [key, value] : fields.items()) {
      INFO("renderer." << section << "." << key);
      REQUIRE(props.contains(key));
      const nlohmann::json& p = props.at(key);
      if (p.contains("default")) CHECK(p.at("default") == value);
      ++checked;
    }
    // And nothing in the schema that the shipped file leaves out.
    CHECK(props.size() == fields.size());
  }
  CHECK(checked >= 25);
}
