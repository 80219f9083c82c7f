// StereoRenderer's private state, shared by stereo_renderer.cc (lighting, eyes, motion blur, the
// frame) and render_scene.cc (the scene's solids and each frame's ground truth). Not part of the
// renderer's interface: include it from those two files only.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <vector>

#include "firmware_sim/world/needle.h"
#include "firmware_sim/world/render_raycast.h"
#include "firmware_sim/world/render_sensor.h"
#include "firmware_sim/world/render_solids.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "firmware_sim/world/workspace.h"

namespace needlepick::sim_world {

struct StereoRenderer::Impl {
  struct EyeState {
    std::unique_ptr<EyeRays> rays;
    SensorModel sensor;
    cv::Mat background;  // exposed radiance of the workspace, before blur and vignetting
    cv::Mat canvas;
    /// One draw list per motion sub-frame (reused from frame to frame).
    std::vector<DrawList> lists;
    cv::Mat accumulator;  // CV_16UC3 sum of the sub-frames
    std::vector<std::uint8_t> jpeg_bytes;
    Vector3 p_E_eye = Vector3::Zero();
    Pose X_CE = Pose::Identity();  // E in this eye's frame
  };

  Impl(const SceneConfig& scene_config, StereoRig camera, RendererConfig renderer_config,
       std::uint64_t random_seed)
      : scene(scene_config),
        needle(scene_config.needle),
        workspace(scene_config.workspace),
        rig(std::move(camera)),
        config(renderer_config),
        seed(random_seed) {
    validate(config);
    rebuild();
  }

  void rebuild();
  void build_solids(const RenderState& state);
  void fill_truth(const RenderState& state, std::int64_t frame_index, RenderTruth& truth);
  void render_eye(Eye eye, std::int64_t frame_index, int subframes, cv::Mat& out);
  int plan_motion(const RenderState& state, std::int64_t frame_index);
  void render(const RenderState& state, std::int64_t frame_index, cv::Mat& left, cv::Mat& right,
              RenderTruth& truth);
  std::uint64_t noise_key(std::int64_t frame_index, Eye eye, std::uint64_t space) const {
    return mix_bits(seed ^ mix_bits(space + 2U * static_cast<std::uint64_t>(frame_index) +
                                    static_cast<std::uint64_t>(eye)));
  }

  SceneConfig scene;
  Needle needle;
  Workspace workspace;
  StereoRig rig;
  RendererConfig config;
  std::uint64_t seed;

  std::array<EyeState, 2> eyes;
  DrawList::Frustum frustum;
  Lighting lighting;
  Vector3 p_E_light = Vector3::Zero();
  Material metal_material;
  Material jaw_material;
  Material marker_material;
  Material shaft_material;
  Material tool_band_material;
  Material wrist_material;
  Material grasper_shaft_material;

  SolidSet solids;
  // Motion blur: the state of the last rendered frame and the sub-frame states of this one
  // (from the exposure's opening to its close, the last being the frame's own state).
  RenderState previous;
  std::int64_t previous_index = -2;
  std::vector<RenderState> substates;
  std::vector<double> breaks;
  std::vector<cv::Point3d> truth_points;
  std::vector<cv::Point2d> truth_px;
  // The tool band: centre and axis of the wrist link, half the band's length (m).
  Vector3 p_E_tool_centre = Vector3::Zero();
  Vector3 tool_axis_E = Vector3::UnitZ();
  double tool_band_half_m = 0.0;
  bool tool_band_drawn = false;
  Vector3 p_E_rcm = Vector3::Zero();
  cv::Mat board_canvas;
  std::vector<RayBoard> board_list;
};

}  // namespace needlepick::sim_world
