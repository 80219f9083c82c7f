// Renderer benchmark: stereo pairs per second of the simulated endoscope on one core,
// at 640x480 and 1920x1080, for the default scene (needle held by the assistant, the PSM
// instrument 10 mm above the needle, default lighting, blur and noise), with the assistant
// moving the needle at 25 fps of simulated time. Prints one JSON object; the figures are for
// reading, no threshold is checked.
//
// Usage: render_bench [--frames N] [--seed S] [--save-sample PREFIX]
//   --save-sample writes PREFIX_left.png and PREFIX_right.png of the last 640x480 frame.
#include <chrono>
#include <cstdlib>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "support/shipped_config.h"

using namespace needlepick;
using namespace needlepick::sim_world;

namespace {

[[noreturn]] void fail(const std::string& code, const std::string& message) {
  std::cout << nlohmann::json{{"error", {{"code", code}, {"message", message}}}}.dump() << "\n";
  std::exit(1);
}

// The instrument straight (no wrist bend) from the RCM with its jaw tip at p_W_tip.
InstrumentState instrument_at(const Scene& scene, const Vector3& p_W_tip, double jaw_rad) {
  InstrumentState s;
  const Vector3 p_R_tip = scene.X_RW() * p_W_tip;
  const Vector3 z = p_R_tip.normalized();
  const Vector3 x = z.cross(Vector3::UnitZ()).normalized();
  s.X_RT.linear().col(0) = x;
  s.X_RT.linear().col(1) = z.cross(x);
  s.X_RT.linear().col(2) = z;
  s.X_RT.translation() = p_R_tip;
  s.p_R_wrist = p_R_tip - (scene.config().instrument.jaw.length_m + 0.0091) * z;
  s.jaw_angle_rad = jaw_rad;
  return s;
}

struct Figures {
  double pairs_per_s = 0.0;
  double setup_s = 0.0;
};

Figures run(Scene& scene, const StereoRig& rig, const RendererConfig& config, int frames,
            std::uint64_t seed, cv::Mat& left, cv::Mat& right) {
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  StereoRenderer renderer(scene.config(), rig, config, seed);
  const auto t1 = Clock::now();
  RenderTruth truth;
  double busy_s = 0.0;
  for (int k = 0; k < frames; ++k) {
    const Timestamp now = from_seconds(k / 25.0);
    scene.step(now);
    const Vector3 p_W_tip = scene.marker_centres_W()[1] + Vector3(0.0, 0.0, 0.010);
    scene.set_instrument(instrument_at(scene, p_W_tip, 0.6));
    const RenderState state = render_state(scene);
    const auto a = Clock::now();
    renderer.render(state, k, left, right, truth);
    busy_s += std::chrono::duration<double>(Clock::now() - a).count();
  }
  return {frames / busy_s, std::chrono::duration<double>(t1 - t0).count()};
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 500;
  std::uint64_t seed = 1;
  std::string sample;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help") {
      std::cout << "usage: render_bench [--frames N] [--seed S] [--save-sample PREFIX]\n";
      return 0;
    }
    if (i + 1 >= argc) fail("invalid_argument", "missing value for " + arg);
    if (arg == "--frames") {
      frames = std::atoi(argv[++i]);
    } else if (arg == "--seed") {
      seed = std::strtoull(argv[++i], nullptr, 10);
    } else if (arg == "--save-sample") {
      sample = argv[++i];
    } else {
      fail("invalid_argument", "unknown option " + arg);
    }
  }
  if (frames < 1) fail("invalid_argument", "--frames must be >= 1");
  try {
    const SyntheticSourceConfig config = load_synthetic_source_config(
        default_renderer_config_path(shipped_config_dir()), shipped_config_dir());
    const StereoRig rig = StereoRig::load(config.camera_calibration);
    Scene scene_vga(load_scene_config(default_scene_config_path(shipped_config_dir())), seed);
    Scene scene_hd(load_scene_config(default_scene_config_path(shipped_config_dir())), seed);
    cv::Mat left;
    cv::Mat right;
    const Figures vga = run(scene_vga, rig, config.renderer, frames, seed, left, right);
    if (!sample.empty()) {
      cv::imwrite(sample + "_left.png", left);
      cv::imwrite(sample + "_right.png", right);
    }
    const Figures hd = run(scene_hd, rig_for_resolution(rig, cv::Size(1920, 1080)), config.renderer,
                           std::max(1, frames / 5), seed, left, right);
    nlohmann::json out{
        {"frames", frames},
        {"640x480", {{"pairs_per_s", vga.pairs_per_s}, {"setup_s", vga.setup_s}}},
        {"1920x1080", {{"pairs_per_s", hd.pairs_per_s}, {"setup_s", hd.setup_s}}},
    };
    std::cout << out.dump() << "\n";
  } catch (const std::exception& e) {
    fail("internal", e.what());
  }
  return 0;
}
