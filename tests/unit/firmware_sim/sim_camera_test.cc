// The simulated camera as make_stereo_source's "sim" kind, registered from the simulation side.
#include "firmware_sim/world/sim_camera.h"

#include <catch2/catch.hpp>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "core/config.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene_config.h"
#include "support/shipped_config.h"
#include "support/temp_dir.h"
#include "vision/stereo_source.h"

using namespace needlepick;

namespace {

StereoSourceConfig shipped_sim_source(int width_px, int height_px) {
  StereoSourceConfig config;
  config.kind = "sim";
  config.sim.renderer_file = sim_world::default_renderer_config_path(shipped_config_dir());
  config.sim.scene_file = sim_world::default_scene_config_path(shipped_config_dir());
  config.sim.config_dir = shipped_config_dir();
  config.sim.seed = 3;
  config.sim.width_px = width_px;
  config.sim.height_px = height_px;
  config.sim.size_origin = "system.json: field '/calibration/image_size_px'";
  return config;
}

}  // namespace

TEST_CASE("make_stereo_source builds the sim kind once the simulation registered it",
          "[firmware_sim][sim_camera]") {
  sim_world::register_sim_camera();
  sim_world::register_sim_camera();  // a second registration changes nothing
  const std::unique_ptr<StereoSource> source = make_stereo_source(shipped_sim_source(640, 360));
  REQUIRE(source != nullptr);
  const auto* camera = dynamic_cast<const sim_world::SimCamera*>(source.get());
  REQUIRE(camera != nullptr);
  CHECK(source->image_size() == cv::Size(640, 360));
  CHECK_FALSE(camera->planes_R().empty());
  const Result<StereoFrame> frame = source->next(Timestamp{0});
  REQUIRE(frame.is_ok());
  CHECK(frame->left.size() == cv::Size(640, 360));
  CHECK(frame->right.size() == cv::Size(640, 360));
}

TEST_CASE("The sim camera refuses a renderer file asking for another image size",
          "[firmware_sim][sim_camera]") {
  sim_world::register_sim_camera();
  needlepick::testing::TempDir dir("sim_camera_size");
  const std::filesystem::path shipped =
      sim_world::default_renderer_config_path(shipped_config_dir());
  nlohmann::json renderer = nlohmann::json::parse(needlepick::testing::read_bytes(shipped));
  renderer["camera_calibration"] =
      (shipped.parent_path() / renderer["camera_calibration"].get<std::string>()).string();
  renderer["resolution_px"] = {320, 240};
  StereoSourceConfig config = shipped_sim_source(640, 360);
  config.sim.renderer_file = dir / "renderer.json";
  std::ofstream(config.sim.renderer_file) << renderer.dump(2);
  try {
    (void)make_stereo_source(config);
    FAIL("a 320x240 renderer file was accepted for a 640x360 calibration");
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    CHECK(what.find("/resolution_px") != std::string::npos);
    CHECK(what.find("320x240") != std::string::npos);
    CHECK(what.find("640x360") != std::string::npos);
    CHECK(what.find("/calibration/image_size_px") != std::string::npos);
  }
}
