#include "firmware_sim/world/render_sensor.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

namespace needlepick::sim_world {

std::uint64_t mix_bits(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

namespace {

// Plain loops over contiguous bytes with no aliasing, which the compiler vectorises (this file
// is built with -O3, see renderer.cmake); no OpenCV call per row.
inline std::uint8_t clamp_u8(int v) { return static_cast<std::uint8_t>(std::clamp(v, 0, 255)); }

void row_vignette(std::uint8_t* __restrict out, const std::uint8_t* __restrict in,
                  const std::uint16_t* __restrict gain, int n) {
  for (int i = 0; i < n; ++i) {
    out[i] = static_cast<std::uint8_t>(std::min(255, (in[i] * gain[i] + 128) >> 8));
  }
}

// out = v + noise scaled by the standard deviation at v: (z * sigma_q[v] + 128) >> 8, z of
// standard deviation 16 and sigma_q = 16 * sigma, i.e. z * sigma / 16 rounded.
inline std::uint8_t add_noise(int v, int z, const std::int16_t* __restrict sigma_q) {
  return clamp_u8(v + ((z * sigma_q[v] + 128) >> 8));
}

void row_vignette_noise(std::uint8_t* __restrict out, const std::uint8_t* __restrict in,
                        const std::uint16_t* __restrict gain, const std::int8_t* __restrict noise,
                        const std::int16_t* __restrict sigma_q, int sign, int n) {
  for (int i = 0; i < n; ++i) {
    const int v = std::min(255, (in[i] * gain[i] + 128) >> 8);
    out[i] = add_noise(v, sign * noise[i], sigma_q);
  }
}

// The static background's noise: the standard deviation of each pixel is precomputed (no table
// look-up, so the loop vectorises).
template <int kSign>
void row_noise(std::uint8_t* __restrict out, const std::uint8_t* __restrict in,
               const std::int8_t* __restrict noise, const std::int16_t* __restrict sigma_q, int n) {
  for (int i = 0; i < n; ++i) {
    out[i] = clamp_u8(in[i] + ((kSign * noise[i] * sigma_q[i] + 128) >> 8));
  }
}

void row_noise(std::uint8_t* out, const std::uint8_t* in, const std::int8_t* noise,
               const std::int16_t* sigma_q, int sign, int n) {
  if (sign > 0) {
    row_noise<1>(out, in, noise, sigma_q, n);
  } else {
    row_noise<-1>(out, in, noise, sigma_q, n);
  }
}

cv::Rect grow(cv::Rect r, int by, cv::Size size) {
  if (r.empty()) return {};
  return cv::Rect(r.x - by, r.y - by, r.width + 2 * by, r.height + 2 * by) &
         cv::Rect(0, 0, size.width, size.height);
}

}  // namespace

void SensorModel::configure(cv::Size size, cv::Point2d principal_point_px,
                            const SensorParams& params, std::uint64_t seed) {
  const double vignetting = params.vignetting;
  const double blur_sigma_px = params.blur_sigma_px;
  size_ = size;
  blur_sigma_ = blur_sigma_px;
  // A 2-sigma support keeps 95 % of the kernel's mass; the kernel is renormalised.
  blur_radius_ =
      blur_sigma_px > 0.0 ? std::max(1, static_cast<int>(std::ceil(2.0 * blur_sigma_px))) : 0;
  gain_q8_.resize(static_cast<std::size_t>(size.width) * static_cast<std::size_t>(size.height) *
                  3U);
  double r_corner2 = 0.0;
  for (const cv::Point2d corner :
       {cv::Point2d(-0.5, -0.5), cv::Point2d(size.width - 0.5, -0.5),
        cv::Point2d(-0.5, size.height - 0.5), cv::Point2d(size.width - 0.5, size.height - 0.5)}) {
    const cv::Point2d d = corner - principal_point_px;
    r_corner2 = std::max(r_corner2, d.dot(d));
  }
  std::size_t k = 0;
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      const double dx = x - principal_point_px.x;
      const double dy = y - principal_point_px.y;
      const double g = std::max(0.0, 1.0 - vignetting * (dx * dx + dy * dy) / r_corner2);
      for (int c = 0; c < 3; ++c) {
        gain_q8_[k++] = static_cast<std::uint16_t>(std::lround(g * params.channel_gain[c] * 256.0));
      }
    }
  }
  noise_ = params.read_noise_std > 0.0 || params.shot_grey_per_electron > 0.0;
  for (int v = 0; v < 256; ++v) {
    const double sigma = std::sqrt(params.read_noise_std * params.read_noise_std +
                                   params.shot_grey_per_electron * v);
    sigma_q_[static_cast<std::size_t>(v)] =
        static_cast<std::int16_t>(std::min(32767L, std::lround(16.0 * sigma)));
  }
  if (noise_) {
    noise_tile_.create(size.height + kNoiseMargin, size.width + kNoiseMargin, CV_8SC3);
    // Near-Gaussian from the sum of four uniform bytes (Irwin-Hall: mean 510, standard
    // deviation 147.80, tails at 3.45 sigma): a 1920x1080 tile in tens of milliseconds, where
    // a std::normal_distribution takes several times longer.
    constexpr double kSumStd = 147.80138;
    constexpr double kTileStd = 16.0;
    const double scale = kTileStd / kSumStd;
    std::uint64_t counter = mix_bits(seed);
    for (int y = 0; y < noise_tile_.rows; ++y) {
      auto* row = noise_tile_.ptr<std::int8_t>(y);
      const int n = noise_tile_.cols * 3;
      for (int i = 0; i < n; i += 2) {
        const std::uint64_t bits = mix_bits(counter++);
        for (int half = 0; half < 2 && i + half < n; ++half) {
          const std::uint64_t b = bits >> (32 * half);
          const int sum = static_cast<int>((b & 0xffU) + ((b >> 8) & 0xffU) + ((b >> 16) & 0xffU) +
                                           ((b >> 24) & 0xffU));
          const double v = std::nearbyint(scale * (sum - 510));
          row[i + half] = static_cast<std::int8_t>(std::clamp(v, -127.0, 127.0));
        }
      }
    }
  } else {
    noise_tile_.release();
  }
  background_exposed_.create(size, CV_8UC3);
  background_exposed_.setTo(cv::Scalar::all(0));
  blurred_.create(size, CV_8UC3);
}

cv::Rect SensorModel::restore_rect(cv::Rect dirty) const {
  return grow(dirty, 2 * blur_radius_, size_);
}

void SensorModel::blur_into(const cv::Mat& src, cv::Rect roi, cv::Mat& dst) const {
  if (roi.empty()) return;
  const int k = 2 * blur_radius_ + 1;
  // Isolated: pixels outside the roi may hold stale content; only pixels at least one radius
  // inside are used, and at the image edge reflecting at the roi edge is what the whole-frame
  // blur does too.
  cv::GaussianBlur(src(roi), dst(roi), cv::Size(k, k), blur_sigma_, blur_sigma_,
                   cv::BORDER_REFLECT_101 | cv::BORDER_ISOLATED);
}

void SensorModel::set_background(const cv::Mat& radiance) {
  CV_Assert(radiance.size() == size_ && radiance.type() == CV_8UC3);
  const cv::Mat* src = &radiance;
  if (blur_radius_ > 0) {
    blur_into(radiance, cv::Rect(0, 0, size_.width, size_.height), blurred_);
    src = &blurred_;
  }
  const int n = size_.width * 3;
  for (int y = 0; y < size_.height; ++y) {
    row_vignette(background_exposed_.ptr<std::uint8_t>(y), src->ptr<std::uint8_t>(y),
                 gain_q8_.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(n), n);
  }
  background_sigma_q_.resize(gain_q8_.size());
  std::size_t k = 0;
  for (int y = 0; y < size_.height; ++y) {
    const std::uint8_t* b = background_exposed_.ptr<std::uint8_t>(y);
    for (int i = 0; i < n; ++i) background_sigma_q_[k++] = sigma_q_[b[i]];
  }
}

void SensorModel::expose(const cv::Mat& canvas, cv::Rect dirty, std::uint64_t noise_key,
                         cv::Mat& out) {
  CV_Assert(canvas.size() == size_ && canvas.type() == CV_8UC3);
  out.create(size_, CV_8UC3);
  const cv::Rect live = grow(dirty, blur_radius_, size_);
  const cv::Mat* src = &canvas;
  if (blur_radius_ > 0 && !live.empty()) {
    blur_into(canvas, restore_rect(dirty), blurred_);
    src = &blurred_;
  }
  const std::uint64_t h = mix_bits(noise_key);
  const int ox = static_cast<int>(h % kNoiseMargin);
  const int oy = static_cast<int>((h >> 16) % kNoiseMargin);
  const int sign = ((h >> 40) & 1U) != 0 ? -1 : 1;
  const int n = size_.width * 3;
  const int x0 = live.x * 3;
  const int x1 = (live.x + live.width) * 3;
  for (int y = 0; y < size_.height; ++y) {
    std::uint8_t* o = out.ptr<std::uint8_t>(y);
    const std::uint8_t* bg = background_exposed_.ptr<std::uint8_t>(y);
    const std::uint8_t* s = src->ptr<std::uint8_t>(y);
    const std::uint16_t* g =
        gain_q8_.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(n);
    const bool in_live = y >= live.y && y < live.y + live.height;
    if (!noise_) {
      if (!in_live) {
        std::copy(bg, bg + n, o);
        continue;
      }
      std::copy(bg, bg + x0, o);
      row_vignette(o + x0, s + x0, g + x0, x1 - x0);
      std::copy(bg + x1, bg + n, o + x1);
      continue;
    }
    const std::int8_t* z = noise_tile_.ptr<std::int8_t>(y + oy) + ox * 3;
    const std::int16_t* bs =
        background_sigma_q_.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(n);
    if (!in_live) {
      row_noise(o, bg, z, bs, sign, n);
      continue;
    }
    row_noise(o, bg, z, bs, sign, x0);
    row_vignette_noise(o + x0, s + x0, g + x0, z + x0, sigma_q_.data(), sign, x1 - x0);
    row_noise(o + x1, bg + x1, z + x1, bs + x1, sign, n - x1);
  }
}

void SensorModel::expose_full(const cv::Mat& radiance, std::uint64_t noise_key, cv::Mat& out) {
  CV_Assert(radiance.size() == size_ && radiance.type() == CV_8UC3);
  out.create(size_, CV_8UC3);
  const cv::Mat* src = &radiance;
  if (blur_radius_ > 0) {
    blur_into(radiance, cv::Rect(0, 0, size_.width, size_.height), blurred_);
    src = &blurred_;
  }
  const std::uint64_t h = mix_bits(noise_key);
  const int ox = static_cast<int>(h % kNoiseMargin);
  const int oy = static_cast<int>((h >> 16) % kNoiseMargin);
  const int sign = ((h >> 40) & 1U) != 0 ? -1 : 1;
  const int n = size_.width * 3;
  for (int y = 0; y < size_.height; ++y) {
    std::uint8_t* o = out.ptr<std::uint8_t>(y);
    const std::uint8_t* s = src->ptr<std::uint8_t>(y);
    const std::uint16_t* g =
        gain_q8_.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(n);
    if (noise_) {
      row_vignette_noise(o, s, g, noise_tile_.ptr<std::int8_t>(y + oy) + ox * 3, sigma_q_.data(),
                         sign, n);
    } else {
      row_vignette(o, s, g, n);
    }
  }
}

}  // namespace needlepick::sim_world
