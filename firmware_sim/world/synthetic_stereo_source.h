// The simulated endoscope as a StereoSource (vision/stereo_source.h): each `next(now)` is one
// camera frame that renders the Scene's CURRENT state. The source holds the scene by reference
// and never steps it — whoever drives the simulation (lock-step runner, sim backend) advances
// the scene and polls the source at its frame rate, so one scene feeds the camera, the arm and
// the judge consistently. Frame k carries the source stamps k / frame_rate on both eyes;
// capture_stamp is `now`.
//
// Frames are delivered from a small pool of image buffers that is reused once the consumer has
// released a frame (cv::Mat reference counts), so the steady state does not allocate while each
// StereoFrame still owns its pixels.
//
// Fault injection (CameraFaultConfig, seeded): dropped frames (kTimeout, nothing delivered),
// frozen images (the last pair repeated with fresh stamps), and right-eye lag (reported: the
// pair is refused as out of sync, kStale; silent: delivered with forged matching indices).
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "vision/stereo_source.h"

namespace needlepick::sim_world {

/// What the fault injection did so far.
struct CameraFaultStats {
  std::uint64_t dropped = 0;
  /// Deliveries that repeated an older image.
  std::uint64_t frozen = 0;
  /// Frames whose right eye lagged (delivered silently or refused as out of sync).
  std::uint64_t desynced = 0;
};

class SyntheticStereoSource final : public StereoSource {
 public:
  /// Loads the true camera model from `config.camera_calibration` (rescaled to the configured
  /// resolution). `scene` must outlive the source. Throws ConfigError for a bad calibration
  /// file and std::invalid_argument for an invalid config or an empty camera_calibration.
  SyntheticStereoSource(const Scene& scene, const SyntheticSourceConfig& config,
                        std::uint64_t seed);
  /// Same with the camera model given (rescaled when the config asks for another resolution).
  SyntheticStereoSource(const Scene& scene, const StereoRig& rig,
                        const SyntheticSourceConfig& config, std::uint64_t seed);

  /// Renders the scene as the next camera frame. Errors: kTimeout when the fault injection
  /// dropped this frame; kStale when the right eye lags and the lag is reported (counted as
  /// out_of_sync), or has no frame yet (unpaired). Never exhausted.
  Result<StereoFrame> next(Timestamp now) override;
  bool exhausted() const override { return false; }
  cv::Size image_size() const override { return renderer_.image_size(); }
  const StereoSourceStats& stats() const override { return stats_; }

  /// Ground truth of the left image of the last delivered pair, and of its right image (they
  /// differ only while the right eye lags or the camera is frozen on an older pair).
  const RenderTruth& last_truth() const { return left_truth_; }
  const RenderTruth& last_right_truth() const { return right_truth_; }
  const CameraFaultStats& fault_stats() const { return fault_stats_; }
  /// 1 / frame_rate (the simulator is paced like a recorded source).
  std::optional<Duration> frame_period() const override { return period_; }
  /// Frames the camera produced so far (delivered, dropped or refused).
  std::int64_t frames() const { return frame_; }
  const StereoRenderer& renderer() const { return renderer_; }
  StereoRenderer& renderer() { return renderer_; }

 private:
  struct Rendered {
    std::int64_t index = -1;
    cv::Mat right;
    RenderTruth truth;
  };

  /// An image buffer no consumer holds any more, or a new one.
  cv::Mat acquire();
  Timestamp source_stamp(std::int64_t index) const;

  const Scene& scene_;
  SyntheticSourceConfig config_;
  StereoRenderer renderer_;
  Duration period_;
  std::mt19937_64 rng_;
  StereoSourceStats stats_;
  CameraFaultStats fault_stats_;
  std::int64_t frame_ = 0;
  int freeze_left_ = 0;
  int desync_left_ = 0;
  std::vector<cv::Mat> pool_;
  /// Right images of the last lag + 1 frames (only while desync is configured).
  std::vector<Rendered> history_;
  bool have_last_ = false;
  StereoFrame last_;
  RenderTruth left_truth_;
  RenderTruth right_truth_;
  RenderTruth scratch_truth_;
};

/// A builder for make_stereo_source's "synthetic" kind (vision/stereo_source.h), bound to one
/// scene (which must outlive every source it builds).
StereoSourceMaker synthetic_source_maker(const Scene& scene, SyntheticSourceConfig config,
                                         std::uint64_t seed);

}  // namespace needlepick::sim_world
