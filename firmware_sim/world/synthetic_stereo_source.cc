#include "firmware_sim/world/synthetic_stereo_source.h"

#include <atomic>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "firmware_sim/world/render_sensor.h"

namespace needlepick::sim_world {
namespace {

// Enough for a consumer that queues a few frames plus the desync history; beyond it frames are
// allocated unpooled rather than blocking or overwriting a frame someone still holds.
constexpr std::size_t kMaxPool = 16;

StereoRig configured_rig(const StereoRig& rig, const SyntheticSourceConfig& config) {
  if (config.width_px == 0 && config.height_px == 0) return rig;
  return rig_for_resolution(rig, cv::Size(config.width_px, config.height_px));
}

const SyntheticSourceConfig& validated(const SyntheticSourceConfig& config) {
  validate(config);
  return config;
}

const std::filesystem::path& calibration_file(const SyntheticSourceConfig& config) {
  if (validated(config).camera_calibration.empty()) {
    throw std::invalid_argument("camera_calibration: no camera model file given");
  }
  return config.camera_calibration;
}

}  // namespace

SyntheticStereoSource::SyntheticStereoSource(const Scene& scene,
                                             const SyntheticSourceConfig& config,
                                             std::uint64_t seed)
    : SyntheticStereoSource(scene, StereoRig::load(calibration_file(config)), config, seed) {}

SyntheticStereoSource::SyntheticStereoSource(const Scene& scene, const StereoRig& rig,
                                             const SyntheticSourceConfig& config,
                                             std::uint64_t seed)
    : scene_(scene),
      config_(validated(config)),
      renderer_(scene.config(), configured_rig(rig, config), config.renderer, seed),
      period_(from_seconds(1.0 / config.frame_rate_hz)),
      rng_(mix_bits(seed ^ 0xfa175eedULL)) {
  if (config_.faults.desync_probability > 0.0) {
    history_.resize(static_cast<std::size_t>(config_.faults.desync_lag_frames) + 1U);
  }
}

Timestamp SyntheticStereoSource::source_stamp(std::int64_t index) const {
  return from_seconds(static_cast<double>(index) / config_.frame_rate_hz);
}

cv::Mat SyntheticStereoSource::acquire() {
  for (const cv::Mat& m : pool_) {
    // Only the pool holds it: every frame that carried it has been released. Read atomically
    // since a consumer thread may be releasing another reference right now.
    if (m.u != nullptr &&
        std::atomic_ref<int>(m.u->refcount).load(std::memory_order_acquire) == 1) {
      return m;
    }
  }
  cv::Mat m(image_size(), CV_8UC3);
  if (pool_.size() < kMaxPool) pool_.push_back(m);
  return m;
}

Result<StereoFrame> SyntheticStereoSource::next(Timestamp now) {
  const std::int64_t k = frame_++;
  const CameraFaultConfig& f = config_.faults;
  // Three draws every frame, whatever happens, so that enabling one fault never shifts the
  // random sequence of another.
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double u_drop = uniform(rng_);
  const double u_freeze = uniform(rng_);
  const double u_desync = uniform(rng_);

  if (u_drop < f.drop_probability) {
    ++fault_stats_.dropped;
    return Status(StatusCode::kTimeout,
                  "synthetic camera: frame " + std::to_string(k) + " dropped (fault injection)");
  }

  if (freeze_left_ == 0 && have_last_ && u_freeze < f.freeze_probability) {
    freeze_left_ = f.freeze_frames;
  }
  if (freeze_left_ > 0 && have_last_) {
    --freeze_left_;
    ++fault_stats_.frozen;
    StereoFrame out;
    out.left = acquire();
    out.right = acquire();
    last_.left.copyTo(out.left);
    last_.right.copyTo(out.right);
    out.capture_stamp = now;
    out.seq = stats_.pairs_delivered++;
    out.left_source_stamp = out.right_source_stamp = source_stamp(k);
    out.left_index = out.right_index = k;
    last_ = out;
    return out;
  }

  const bool desync_configured = !history_.empty();
  if (desync_configured && desync_left_ == 0 && u_desync < f.desync_probability) {
    desync_left_ = f.desync_frames;
  }
  const bool lagging = desync_left_ > 0;
  if (lagging) --desync_left_;

  StereoFrame out;
  out.left = acquire();
  out.right = acquire();
  renderer_.render(render_state(scene_), k, out.left, out.right, scratch_truth_);
  if (desync_configured) {
    Rendered& slot = history_[static_cast<std::size_t>(k) % history_.size()];
    slot.index = k;
    slot.right = out.right;
    slot.truth = scratch_truth_;
  }
  out.capture_stamp = now;
  out.left_source_stamp = source_stamp(k);
  out.left_index = k;
  if (!lagging) {
    out.right_source_stamp = out.left_source_stamp;
    out.right_index = k;
    left_truth_ = scratch_truth_;
    right_truth_ = scratch_truth_;
  } else {
    ++fault_stats_.desynced;
    const std::int64_t j = k - f.desync_lag_frames;
    const Rendered* old =
        j >= 0 ? &history_[static_cast<std::size_t>(j) % history_.size()] : nullptr;
    if (old == nullptr || old->index != j) {
      ++stats_.unpaired;
      return Status(StatusCode::kStale, "synthetic camera: right eye has no frame " +
                                            std::to_string(j) + " for left frame " +
                                            std::to_string(k));
    }
    if (!f.desync_silent) {
      ++stats_.out_of_sync;
      return Status(StatusCode::kStale, "synthetic camera: right frame " + std::to_string(j) +
                                            " paired with left frame " + std::to_string(k));
    }
    // The right eye's own buffer stays in the history for later frames; deliver a copy.
    out.right = acquire();
    old->right.copyTo(out.right);
    // Unsynchronised cameras stamp whatever they hold with the current frame's index.
    out.right_source_stamp = out.left_source_stamp;
    out.right_index = k;
    left_truth_ = scratch_truth_;
    right_truth_ = old->truth;
  }
  out.seq = stats_.pairs_delivered++;
  last_ = out;
  have_last_ = true;
  return out;
}

StereoSourceMaker synthetic_source_maker(const Scene& scene, SyntheticSourceConfig config,
                                         std::uint64_t seed) {
  return [&scene, config = std::move(config), seed](const StereoSourceConfig&) {
    return std::unique_ptr<StereoSource>(
        std::make_unique<SyntheticStereoSource>(scene, config, seed));
  };
}

}  // namespace needlepick::sim_world
