// The endoscope's optics and sensor after the scene is drawn: Gaussian blur, vignetting and
// additive noise, applied to one eye's 8-bit "exposed radiance" image (the light level and
// exposure gain are already in it). Built for speed: the vignetting is a precomputed per-pixel
// gain, the noise comes from a precomputed Gaussian tile read at a random offset and sign per
// frame (no per-pixel random numbers), and a frame whose dynamic content fills only part of the
// image re-blurs only that part and takes the rest from a cached exposure of the static
// background — giving exactly the same pixels as processing the whole frame.
#pragma once

#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

namespace needlepick::sim_world {

/// The optics and sensor of one eye.
struct SensorParams {
  /// In [0, 1): gain 1 - vignetting * (r / r_corner)^2 about the principal point.
  double vignetting = 0.0;
  /// Signal-independent (read) noise. Unit: grey levels.
  double read_noise_std = 0.0;
  /// Shot noise: grey levels per electron (variance K * v at reading v); 0 disables it.
  double shot_grey_per_electron = 0.0;
  /// Sigma of the optical blur; 0 disables it. Unit: px.
  double blur_sigma_px = 0.0;
  /// White-balance gain per channel (BGR), applied with the vignetting.
  cv::Vec3d channel_gain{1.0, 1.0, 1.0};
};

class SensorModel {
 public:
  /// The noise tile is drawn from `seed`. A pixel reading v (after vignetting and white
  /// balance) gets noise of standard deviation sqrt(read^2 + K v), rounded to whole grey levels
  /// and clipped to about 8 sigma.
  void configure(cv::Size size, cv::Point2d principal_point_px, const SensorParams& params,
                 std::uint64_t seed);

  cv::Size size() const { return size_; }
  /// Pixels of dynamic content must stay this far inside a dirty rectangle (blur support).
  int blur_radius_px() const { return blur_radius_; }

  /// Caches blur + vignetting of the static background `radiance` (8-bit BGR, `size()`).
  void set_background(const cv::Mat& radiance);

  /// `out` = noise + vignetting(blur(canvas)) inside `dirty` grown by the blur radius, and
  /// noise + the cached background exposure elsewhere. `canvas` must equal the background
  /// outside `dirty`, within `dirty` grown by twice the blur radius (see `restore_rect`).
  /// `noise_key` selects the noise offset and sign (same key, same noise).
  void expose(const cv::Mat& canvas, cv::Rect dirty, std::uint64_t noise_key, cv::Mat& out);
  /// The part of the canvas that must hold background (or new content) before `expose`.
  cv::Rect restore_rect(cv::Rect dirty) const;

  /// The whole-frame path, without any background cache: blur, vignetting and noise of
  /// `radiance` (used for calibration views and as the reference of the cached path).
  void expose_full(const cv::Mat& radiance, std::uint64_t noise_key, cv::Mat& out);

 private:
  static constexpr int kNoiseMargin = 61;

  void blur_into(const cv::Mat& src, cv::Rect roi, cv::Mat& dst) const;

  cv::Size size_;
  int blur_radius_ = 0;
  double blur_sigma_ = 0.0;
  bool noise_ = false;
  /// Vignetting gain per pixel and channel, 8 fractional bits.
  std::vector<std::uint16_t> gain_q8_;
  /// Noise tile (size + margin), 3 channels, standard deviation kTileStd.
  cv::Mat noise_tile_;
  /// Noise standard deviation per reading 0-255, times 16 * 256 / kTileStd (see expose).
  std::array<std::int16_t, 256> sigma_q_{};
  cv::Mat background_exposed_;
  /// sigma_q_ of each pixel and channel of background_exposed_.
  std::vector<std::int16_t> background_sigma_q_;
  cv::Mat blurred_;
};

/// 64-bit mix (splitmix64's finaliser): decorrelates seeds, frame indices and eyes.
std::uint64_t mix_bits(std::uint64_t x);

}  // namespace needlepick::sim_world
