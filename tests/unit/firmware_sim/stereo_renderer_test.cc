#include "firmware_sim/world/stereo_renderer.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "firmware_sim/world/render_sensor.h"
#include "render_test_support.h"
#include "support/shipped_config.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using namespace needlepick::sim_world::testing;

namespace {

constexpr std::array<Eye, 2> kEyes{Eye::kLeft, Eye::kRight};

const cv::Mat& image_of(Eye eye, const cv::Mat& left, const cv::Mat& right) {
  return eye == Eye::kLeft ? left : right;
}

double mean_grey(const cv::Mat& bgr) {
  const cv::Scalar m = cv::mean(bgr);
  return (m[0] + m[1] + m[2]) / 3.0;
}

}  // namespace

TEST_CASE("Rendered images have the rig's size and are 8-bit BGR", "[firmware_sim][renderer]") {
  Scene scene(still_scene_config(), 1);
  const StereoRig rig = shipped_rig();
  StereoRenderer renderer(scene.config(), rig, RendererConfig{}, 1);
  cv::Mat left;
  cv::Mat right;
  RenderTruth truth;
  renderer.render(render_state(scene), 0, left, right, truth);
  CHECK(left.size() == cv::Size(640, 480));
  CHECK(right.size() == cv::Size(640, 480));
  CHECK(left.type() == CV_8UC3);
  CHECK(right.type() == CV_8UC3);
  CHECK(truth.needle_present);
  CHECK(truth.instrument_present);
  CHECK(truth.grasper_present);

  SECTION("and any other resolution through rig_for_resolution") {
    const StereoRig hd = rig_for_resolution(rig, cv::Size(1920, 1080));
    StereoRenderer big(scene.config(), hd, clean_config(), 1);
    RenderTruth hd_truth;
    big.render(needle_only(scene), 0, left, right, hd_truth);
    CHECK(left.size() == cv::Size(1920, 1080));
    CHECK(right.size() == cv::Size(1920, 1080));
    // Three times the width: the markers land three times as far from the image centre's
    // reference, shifted by the vertical crop.
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      const cv::Point2d p = hd_truth.eye(Eye::kLeft).marker_px[m];
      const cv::Point2d q = truth.eye(Eye::kLeft).marker_px[m];
      CHECK(p.x == Approx((q.x + 0.5) * 3.0 - 0.5).margin(1e-6));
      CHECK(p.y == Approx((q.y + 0.5) * 3.0 - 0.5 + 0.5 * (1080 - 480 * 3)).margin(1e-6));
    }
  }
}

TEST_CASE("Green marker blobs appear at the ground-truth pixels", "[firmware_sim][renderer]") {
  Scene scene(still_scene_config(), 3);
  const bool noisy = GENERATE(false, true);
  RendererConfig config = noisy ? RendererConfig{} : clean_config();
  StereoRenderer renderer(scene.config(), shipped_rig(), config, 7);
  cv::Mat left;
  cv::Mat right;
  RenderTruth truth;
  renderer.render(needle_only(scene), 0, left, right, truth);
  for (const Eye eye : kEyes) {
    INFO("eye " << static_cast<int>(eye) << (noisy ? " with noise and blur" : " clean"));
    // With every effect on, JPEG's 4:2:0 chroma bleeds a little green into the white glint of
    // the bare wire beside a band: specks of a few pixels, not bands.
    const std::vector<Blob> found = blobs(green_mask(image_of(eye, left, right)), noisy ? 20 : 4);
    REQUIRE(found.size() == kMarkerCount);
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      CHECK(truth.eye(eye).marker_visibility[m] == 1.0);
      // The glint's desaturated core and JPEG's chroma shift a band's green centroid by up to
      // about a pixel.
      CHECK(nearest_blob(found, truth.eye(eye).marker_px[m]) < (noisy ? 1.2 : 0.5));
    }
  }
  // Ground truth agrees with the scene's own.
  const auto p_E = scene.marker_centres_E();
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    CHECK((truth.p_E_markers[m] - p_E[m]).norm() < 1e-12);
  }
  CHECK(truth.X_EN.isApprox(scene.X_EN(), 1e-12));
}

TEST_CASE("An instrument between the camera and a marker hides it", "[firmware_sim][renderer]") {
  Scene scene(still_scene_config(), 1);
  StereoRenderer renderer(scene.config(), shipped_rig(), clean_config(), 1);
  const Vector3 p_E_middle = scene.marker_centres_E()[1];
  // The shaft crosses the line of sight of the middle marker at 60 % of its depth, running
  // along x_E so that it hides the marker from both eyes.
  RenderState state = needle_only(scene);
  state.instrument = instrument_along(0.6 * p_E_middle + Vector3(0.006, 0.0, 0.0), Vector3::UnitX(),
                                      0.3, scene.config().instrument.jaw.length_m);
  cv::Mat left;
  cv::Mat right;
  RenderTruth truth;
  renderer.render(state, 0, left, right, truth);
  for (const Eye eye : kEyes) {
    INFO("eye " << static_cast<int>(eye));
    const EyeTruth& et = truth.eye(eye);
    CHECK(et.marker_visibility[1] == 0.0);
    const std::vector<Blob> found = blobs(green_mask(image_of(eye, left, right)), 1);
    CHECK(nearest_blob(found, et.marker_px[1]) > 8.0);
    // Whatever the ray test calls visible is really there (its centroid a little off when the
    // shaft's outline clips the band's side: the test samples the band's centre line).
    for (std::size_t m : {std::size_t{0}, std::size_t{2}}) {
      if (et.marker_visibility[m] == 1.0) CHECK(nearest_blob(found, et.marker_px[m]) < 1.5);
      if (et.marker_visibility[m] == 0.0) CHECK(nearest_blob(found, et.marker_px[m]) > 8.0);
    }
  }

  SECTION("and the same instrument behind the needle does not") {
    state.instrument =
        instrument_along(1.3 * p_E_middle + Vector3(0.006, 0.0, 0.0), Vector3::UnitX(), 0.3,
                         scene.config().instrument.jaw.length_m);
    renderer.render(state, 1, left, right, truth);
    for (const Eye eye : kEyes) {
      const std::vector<Blob> found = blobs(green_mask(image_of(eye, left, right)));
      for (std::size_t m = 0; m < kMarkerCount; ++m) {
        CHECK(truth.eye(eye).marker_visibility[m] == 1.0);
        CHECK(nearest_blob(found, truth.eye(eye).marker_px[m]) < 0.5);
      }
    }
  }
}

TEST_CASE("The tool band is drawn where its ground truth says", "[firmware_sim][renderer]") {
  Scene scene(still_scene_config(), 1);
  StereoRenderer renderer(scene.config(), shipped_rig(), clean_config(), 1);
  // The instrument approaching the needle from above, coming down from the RCM as in the task.
  const Vector3 p_W_tip = scene.marker_centres_W()[1] + Vector3(0.0, 0.0, 0.006);
  const Pose X_EW = scene.X_WE().inverse();
  const Vector3 p_E_tip = X_EW * p_W_tip;
  const Vector3 p_E_rcm = X_EW * scene.X_RW().inverse().translation();
  const Vector3 dir = (p_E_tip - p_E_rcm).normalized();
  const double jaw_length = scene.config().instrument.jaw.length_m;
  RenderState state = needle_only(scene);
  state.instrument = instrument_along(p_E_tip - (0.0091 + jaw_length) * dir, dir, 0.5, jaw_length);
  state.instrument->p_E_rcm = p_E_rcm;
  cv::Mat left;
  cv::Mat right;
  RenderTruth truth;
  renderer.render(state, 0, left, right, truth);
  CHECK((truth.X_ET.translation() - p_E_tip).norm() < 1e-12);
  for (const Eye eye : kEyes) {
    INFO("eye " << static_cast<int>(eye));
    const EyeTruth& et = truth.eye(eye);
    CHECK(et.tool_tip_in_image);
    REQUIRE(et.tool_marker_visibility == 1.0);
    const std::vector<Blob> found = blobs(blue_mask(image_of(eye, left, right)), 20);
    REQUIRE(found.size() == 1);
    CHECK(cv::norm(found.front().centroid - et.tool_marker_px) < 1.0);
    // Nothing of the instrument is green.
    CHECK(blobs(green_mask(image_of(eye, left, right))).size() == kMarkerCount);
  }
}

TEST_CASE("An empty scene has no green pixels", "[firmware_sim][renderer]") {
  Scene scene(still_scene_config(), 1);
  RenderState state = render_state(scene);
  state.X_EN.reset();
  // The instrument in view, so that its metal and blue band are checked too.
  state.instrument =
      instrument_along(scene.marker_centres_E()[1] + Vector3(0.0, -0.01, -0.01),
                       Vector3(0.3, 1.0, 0.2), 0.6, scene.config().instrument.jaw.length_m);
  cv::Mat left;
  cv::Mat right;
  RenderTruth truth;
  SECTION("not a single green pixel in a clean image") {
    StereoRenderer renderer(scene.config(), shipped_rig(), clean_config(), 1);
    renderer.render(state, 0, left, right, truth);
    CHECK(cv::countNonZero(green_mask(left)) == 0);
    CHECK(cv::countNonZero(green_mask(right)) == 0);
  }
  SECTION("with sensor noise, only isolated dark noise pixels") {
    // Chroma noise on near-black pixels can look green to a plain HSV threshold, as on a real
    // sensor; it never forms a blob and is never bright.
    StereoRenderer renderer(scene.config(), shipped_rig(), RendererConfig{}, 1);
    renderer.render(state, 0, left, right, truth);
    for (const cv::Mat* image : {&left, &right}) {
      CHECK(blobs(green_mask(*image), 3).empty());
      cv::Mat hsv;
      cv::cvtColor(*image, hsv, cv::COLOR_BGR2HSV);
      cv::Mat bright_green;
      cv::inRange(hsv, cv::Scalar(40, 77, 64), cv::Scalar(80, 255, 255), bright_green);
      CHECK(cv::countNonZero(bright_green) == 0);
    }
  }
  CHECK_FALSE(truth.needle_present);
  for (const Eye eye : kEyes) {
    for (double v : truth.eye(eye).marker_visibility) CHECK(v == 0.0);
  }
}

TEST_CASE("Rendering is deterministic for a seed and frame index", "[firmware_sim][renderer]") {
  Scene scene(still_scene_config(), 1);
  const RenderState state = render_state(scene);
  StereoRenderer a(scene.config(), shipped_rig(), RendererConfig{}, 11);
  StereoRenderer b(scene.config(), shipped_rig(), RendererConfig{}, 11);
  StereoRenderer c(scene.config(), shipped_rig(), RendererConfig{}, 12);
  cv::Mat la, ra, lb, rb, lc, rc;
  RenderTruth truth;
  a.render(state, 5, la, ra, truth);
  b.render(state, 5, lb, rb, truth);
  c.render(state, 5, lc, rc, truth);
  CHECK(cv::norm(la, lb, cv::NORM_INF) == 0.0);
  CHECK(cv::norm(ra, rb, cv::NORM_INF) == 0.0);
  CHECK(cv::norm(la, lc, cv::NORM_INF) > 0.0);
  // Another frame index draws another noise pattern; the same index again repeats it.
  cv::Mat l6, r6;
  a.render(state, 6, l6, r6, truth);
  CHECK(cv::norm(la, l6, cv::NORM_INF) > 0.0);
  a.render(state, 5, l6, r6, truth);
  CHECK(cv::norm(la, l6, cv::NORM_INF) == 0.0);
  // The two eyes never share a noise pattern: the noise of the difference image is not zero
  // where the views agree (the far background).
  CHECK(cv::norm(la(cv::Rect(0, 0, 20, 20)), ra(cv::Rect(0, 0, 20, 20)), cv::NORM_INF) > 0.0);
}

TEST_CASE("Noise, blur and light level change the image as configured",
          "[firmware_sim][renderer]") {
  Scene scene(still_scene_config(), 1);
  const RenderState state = render_state(scene);
  const StereoRig rig = shipped_rig();
  cv::Mat clean_l, clean_r, l, r;
  RenderTruth truth;
  StereoRenderer clean(scene.config(), rig, clean_config(), 1);
  clean.render(state, 0, clean_l, clean_r, truth);

  SECTION("noise has the configured standard deviation") {
    RendererConfig c = clean_config();
    c.sensor.noise_std = 4.0;
    StereoRenderer noisy(scene.config(), rig, c, 1);
    noisy.render(state, 0, l, r, truth);
    cv::Mat diff;
    cv::subtract(l, clean_l, diff, cv::noArray(), CV_32F);
    // Away from saturation and black, the noise is not clipped.
    cv::Mat grey;
    cv::cvtColor(clean_l, grey, cv::COLOR_BGR2GRAY);
    cv::Mat unclipped = (grey > 20) & (grey < 230);
    REQUIRE(cv::countNonZero(unclipped) > 10000);
    cv::Scalar mean, std;
    cv::meanStdDev(diff, mean, std, unclipped);
    for (int ch = 0; ch < 3; ++ch) {
      CHECK(std[ch] == Approx(4.0).epsilon(0.1));
      CHECK(std::abs(mean[ch]) < 0.5);
    }
  }
  SECTION("blur removes fine detail") {
    RendererConfig c = clean_config();
    c.sensor.blur_sigma_px = 1.0;
    StereoRenderer blurred(scene.config(), rig, c, 1);
    blurred.render(state, 0, l, r, truth);
    const auto detail = [](const cv::Mat& bgr) {
      cv::Mat grey, lap;
      cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
      cv::Laplacian(grey, lap, CV_32F);
      cv::Scalar m, s;
      cv::meanStdDev(lap, m, s);
      return s[0];
    };
    CHECK(detail(l) < 0.7 * detail(clean_l));
  }
  SECTION("the light level scales the brightness") {
    RendererConfig c = clean_config();
    c.lighting.light_level_percent = 15.0;  // half the default 30
    StereoRenderer dim(scene.config(), rig, c, 1);
    dim.render(state, 0, l, r, truth);
    CHECK(mean_grey(l) / mean_grey(clean_l) == Approx(0.5).epsilon(0.06));
    // Dim light still leaves the markers segmentable (the paper's point of the dim setting is
    // fewer highlights, not lost markers).
    CHECK(blobs(green_mask(l)).size() == kMarkerCount);
  }
  SECTION("vignetting darkens the corners") {
    RendererConfig c = clean_config();
    c.lighting.vignetting = 0.0;
    StereoRenderer flat(scene.config(), rig, c, 1);
    flat.render(state, 0, l, r, truth);
    const cv::Rect corner(600, 440, 40, 40);
    const cv::Rect centre(300, 220, 40, 40);
    const double vignetted = mean_grey(clean_l(corner)) / mean_grey(l(corner));
    CHECK(vignetted == Approx(1.0 - 0.35 * 0.87).epsilon(0.05));
    CHECK(mean_grey(clean_l(centre)) / mean_grey(l(centre)) > 0.97);
  }
}

TEST_CASE("The cached-background path equals whole-frame processing", "[firmware_sim][renderer]") {
  const cv::Size size(160, 120);
  cv::Mat background(size, CV_8UC3);
  cv::randu(background, cv::Scalar::all(0), cv::Scalar::all(255));
  const double blur = GENERATE(0.0, 0.5, 1.3);
  const double noise = GENERATE(0.0, 3.0);
  SensorModel sensor;
  const double shot = GENERATE(0.0, 0.08);
  SensorParams params;
  params.vignetting = 0.3;
  params.read_noise_std = noise;
  params.shot_grey_per_electron = shot;
  params.blur_sigma_px = blur;
  params.channel_gain = cv::Vec3d(1.1, 1.0, 1.05);
  sensor.configure(size, cv::Point2d(80.0, 60.0), params, 5);
  sensor.set_background(background);
  cv::Mat canvas = background.clone();
  const cv::Rect dirty = GENERATE(cv::Rect(30, 20, 40, 30), cv::Rect(0, 0, 20, 10),
                                  cv::Rect(140, 100, 20, 20), cv::Rect());
  if (!dirty.empty()) cv::rectangle(canvas, dirty, cv::Scalar(10, 200, 30), cv::FILLED);
  cv::Mat cached, full;
  sensor.expose(canvas, dirty, 42, cached);
  sensor.expose_full(canvas, 42, full);
  INFO("blur " << blur << " noise " << noise << " shot " << shot << " dirty " << dirty);
  CHECK(cv::norm(cached, full, cv::NORM_INF) == 0.0);
}

TEST_CASE("Calibration boards are found with corners at the ground truth",
          "[firmware_sim][renderer][calibration]") {
  Scene scene(still_scene_config(), 1);
  StereoRenderer renderer(scene.config(), shipped_rig(), RendererConfig{}, 3);
  const ChessboardSpec spec;  // 9 x 6 inner corners, 3 mm squares
  // The board about 60 mm in front of the left camera, centred between the eyes, tilted.
  const auto [tilt_x, tilt_y, spin] = GENERATE(table<double, double, double>(
      {{0.0, 0.0, 0.0}, {0.35, 0.0, 0.1}, {-0.2, 0.4, -0.3}, {0.3, -0.35, 0.6}}));
  Pose X_EB = Pose::Identity();
  X_EB.linear() =
      (Eigen::AngleAxisd(tilt_x, Vector3::UnitX()) * Eigen::AngleAxisd(tilt_y, Vector3::UnitY()) *
       Eigen::AngleAxisd(spin, Vector3::UnitZ()))
          .toRotationMatrix();
  const Vector3 centre_B(0.5 * (spec.cols - 1) * spec.square_m,
                         0.5 * (spec.rows - 1) * spec.square_m, 0.0);
  X_EB.translation() = Vector3(0.00275, 0.0, 0.06) - X_EB.linear() * centre_B;
  cv::Mat left, right;
  ChessboardTruth truth;
  renderer.render_chessboard(spec, X_EB, 0, left, right, truth);
  REQUIRE(truth.object_points.size() == 54U);
  for (const Eye eye : kEyes) {
    INFO("eye " << static_cast<int>(eye) << " tilt " << tilt_x << ", " << tilt_y);
    const std::size_t e = static_cast<std::size_t>(eye);
    REQUIRE(truth.all_corners_in_image[e]);
    cv::Mat grey;
    cv::cvtColor(image_of(eye, left, right), grey, cv::COLOR_BGR2GRAY);
    std::vector<cv::Point2f> corners;
    REQUIRE(cv::findChessboardCorners(grey, cv::Size(spec.cols, spec.rows), corners,
                                      cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE));
    cv::cornerSubPix(grey, corners, cv::Size(5, 5), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS | cv::TermCriteria::COUNT, 50, 1e-3));
    REQUIRE(corners.size() == truth.corners_px[e].size());
    // OpenCV may report the grid from either end.
    double forward = 0.0;
    double backward = 0.0;
    const std::size_t n = corners.size();
    for (std::size_t k = 0; k < n; ++k) {
      const cv::Point2d found(corners[k].x, corners[k].y);
      forward = std::max(forward, cv::norm(found - truth.corners_px[e][k]));
      backward = std::max(backward, cv::norm(found - truth.corners_px[e][n - 1 - k]));
    }
    CHECK(std::min(forward, backward) < 0.3);
  }
}

TEST_CASE("Renderer configuration loads strictly", "[firmware_sim][renderer][config]") {
  const SyntheticSourceConfig shipped = load_synthetic_source_config(
      default_renderer_config_path(shipped_config_dir()), shipped_config_dir());
  CHECK(shipped.renderer.lighting.light_level_percent == 30.0);
  CHECK(shipped.frame_rate_hz == 25.0);
  CHECK(shipped.camera_calibration.filename() == "sim_endoscope.yaml");

  const auto error_field = [](const std::string& body) -> std::string {
    const nlohmann::json doc = nlohmann::json::parse(
        R"({"$schema": "../schemas/renderer.schema.json", "version": 1, )" + body + "}");
    try {
      ConfigReader root(doc, "renderer.json");
      root.check_header("renderer.schema.json", 1);
      parse_synthetic_source_config(root, ".", shipped_config_dir());
    } catch (const ConfigError& e) {
      CHECK(e.file() == "renderer.json");
      return e.field();
    }
    return "<no error>";
  };
  CHECK(error_field(R"("frame_rate_hz": 60)") == "<no error>");
  CHECK(error_field(R"("renderer": {"lighting": {"vignetting": 1.5}})") ==
        "/renderer/lighting/vignetting");
  CHECK(error_field(R"("renderer": {"sensor": {"noise": 2}})") == "/renderer/sensor/noise");
  CHECK(error_field(R"("renderer": {"appearance": {"marker_albedo_bgr": [0, 2, 0]}})") ==
        "/renderer/appearance/marker_albedo_bgr");
  CHECK(error_field(R"("resolution_px": [1920.5, 1080])") == "/resolution_px");
  CHECK(error_field(R"("faults": {"drop_probability": 2})") == "/faults/drop_probability");
}
