// The simulated endoscope as the `sim` camera source of `needlepick run`: a
// StereoSource that owns the simulated scene and renders it. Each `next(now)` advances the scene
// to `now` (its clock starts at the camera's first frame) and renders one frame through
// SyntheticStereoSource, so the renderer's camera-fault injection (dropped, frozen, lagging
// eye) reaches the pipeline like a real camera's faults do.
//
// The instrument the camera films is fed from outside (`feed_instrument`, one other thread: the
// control thread, with the simulated arm's true joints or a real arm's measured ones), and a
// fresh scene is requested with `request_reset` (the task thread, on `reset`, so that the next
// grasp has a needle held by the assistant). Both are lock-free hand-offs; everything else is
// the capture thread's.
//
// register_sim_camera() adds it to make_stereo_source (vision/stereo_source.h) as the "sim"
// kind, which vision does not know otherwise.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/latest_value.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/synthetic_stereo_source.h"
#include "vision/stereo_rig.h"
#include "vision/stereo_source.h"

namespace needlepick::sim_world {

class SimCamera final : public StereoSource {
 public:
  /// `rig` is the TRUE camera (already at the delivered resolution). Throws
  /// std::invalid_argument for an invalid scene or camera config.
  SimCamera(SceneConfig scene, const StereoRig& rig, const SyntheticSourceConfig& camera,
            std::uint64_t seed);
  ~SimCamera() override;

  Result<StereoFrame> next(Timestamp now) override;
  bool exhausted() const override { return false; }
  cv::Size image_size() const override { return rig_.image_size(); }
  const StereoSourceStats& stats() const override { return stats_; }
  std::optional<Duration> frame_period() const override { return period_; }

  /// Any thread but the capture thread (one writer): the instrument's true state.
  void feed_instrument(const InstrumentState& state) { instrument_.write(state); }
  /// Any thread (one writer): start a fresh scene (seed + number of resets) at the next frame.
  void request_reset() { reset_.store(true, std::memory_order_release); }

  /// The workspace boards in R as quads (for the 3D view); fixed for the camera's life.
  const std::vector<std::array<Vector3, 4>>& planes_R() const { return planes_R_; }
  /// Capture thread only: the scene as rendered by the last `next`.
  const Scene& scene() const { return *scene_; }
  const CameraFaultStats& fault_stats() const { return fault_stats_; }

 private:
  void make_scene(Timestamp now);

  SceneConfig scene_config_;
  StereoRig rig_;
  SyntheticSourceConfig camera_;
  std::uint64_t seed_;
  Duration period_;
  std::unique_ptr<Scene> scene_;
  std::unique_ptr<SyntheticStereoSource> source_;
  Timestamp epoch_{0};
  bool started_ = false;
  std::uint64_t resets_ = 0;
  InstrumentState instrument_now_;
  bool have_instrument_ = false;
  LatestValue<InstrumentState> instrument_;
  std::atomic<bool> reset_{false};
  std::vector<std::array<Vector3, 4>> planes_R_;
  // Summed over the scenes.
  StereoSourceStats stats_, base_stats_;
  CameraFaultStats fault_stats_, base_faults_;
  std::int64_t index_offset_ = 0;
  std::uint64_t next_seq_ = 0;
};

/// Builds the "sim" kind of make_stereo_source from `config.sim`: the camera of its renderer file
/// filming the scene of its scene file. Throws ConfigError naming the file and field when the
/// renderer file asks for another image size than `config.sim`'s (the calibrated one).
std::unique_ptr<SimCamera> make_sim_camera(const SimSourceOptions& options);

/// Registers make_sim_camera as make_stereo_source's "sim" kind. Programs that offer the
/// simulated camera call it once at start-up, before any thread calls make_stereo_source;
/// calling it again changes nothing.
void register_sim_camera();

}  // namespace needlepick::sim_world
