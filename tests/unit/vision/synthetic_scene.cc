#include "synthetic_scene.h"

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

#include "support/shipped_config.h"
#include "vision/vision_config.h"

namespace needlepick::test {
namespace {

constexpr int kShift = 4;  // draw with 1/16 px precision
constexpr double kScale = 1 << kShift;
/// The needle is drawn at this many times the resolution and area-averaged down: OpenCV's thick
/// anti-aliased polylines are otherwise off by ~0.1 px, which is 0.25 mm of depth at 80 mm.
constexpr int kSupersample = 4;

cv::Point fixed_point(const cv::Point2d& p, double scale = 1.0) {
  return {static_cast<int>(std::lround(p.x * scale * kScale)),
          static_cast<int>(std::lround(p.y * scale * kScale))};
}

/// Pixel centres are integers at both resolutions: x_hi = S·x + (S − 1)/2.
cv::Point2d to_supersampled(const cv::Point2d& p) {
  return {kSupersample * p.x + 0.5 * (kSupersample - 1),
          kSupersample * p.y + 0.5 * (kSupersample - 1)};
}

cv::Mat background(cv::Size size, std::mt19937& rng, const SceneOptions& options) {
  // Low-frequency tissue texture: coarse random field upsampled, around a pink base colour.
  cv::Mat coarse(size.height / 24 + 2, size.width / 24 + 2, CV_32FC3);
  cv::randn(coarse, cv::Scalar(0, 0, 0),
            options.texture ? cv::Scalar(18, 16, 22) : cv::Scalar(0, 0, 0));
  cv::Mat field;
  cv::resize(coarse, field, size, 0, 0, cv::INTER_CUBIC);
  cv::Mat base(size, CV_32FC3, cv::Scalar(135, 115, 205));  // BGR pink
  cv::Mat image;
  cv::add(base, field, image);
  cv::Mat out;
  image.convertTo(out, CV_8UC3);
  std::uniform_real_distribution<double> ux(0.0, size.width), uy(0.0, size.height);
  for (int i = 0; i < (options.texture ? 6 : 0); ++i) {  // vessels
    std::vector<cv::Point> curve;
    cv::Point2d p(ux(rng), uy(rng));
    const cv::Point2d dir(ux(rng) - size.width / 2.0, uy(rng) - size.height / 2.0);
    for (int k = 0; k < 12; ++k) {
      curve.push_back(fixed_point(p));
      p += dir * (0.04 + 0.01 * std::sin(k));
      p.y += 6.0 * std::sin(0.7 * k + i);
    }
    cv::polylines(out, curve, false, cv::Scalar(70, 45, 150), 2, cv::LINE_AA, kShift);
  }
  if (options.distractors) {
    for (int i = 0; i < 10; ++i) {
      const cv::Point c = fixed_point({ux(rng), uy(rng)});
      const cv::Scalar colours[] = {cv::Scalar(120, 90, 220), cv::Scalar(60, 40, 170),
                                    cv::Scalar(150, 150, 155), cv::Scalar(95, 100, 105),
                                    cv::Scalar(160, 140, 150)};
      cv::circle(out, c, static_cast<int>(kScale * (4 + i % 5) * 2), colours[i % 5], cv::FILLED,
                 cv::LINE_AA, kShift);
    }
    for (int i = 0; i < 8; ++i) {  // specular highlights
      cv::circle(out, fixed_point({ux(rng), uy(rng)}), static_cast<int>(kScale * (2 + i % 3)),
                 cv::Scalar(250, 252, 255), cv::FILLED, cv::LINE_AA, kShift);
    }
  }
  return out;
}

void draw_arc(cv::Mat& image, const StereoRig& rig, Eye eye, const NeedleModel& model,
              const Pose& X_EN, double s0, double s1, const cv::Scalar& colour) {
  const int samples = std::max(8, static_cast<int>(std::ceil((s1 - s0) * 400.0)));
  std::vector<cv::Point3d> p_E;
  double depth = 0.0;
  for (int k = 0; k <= samples; ++k) {
    const double s = s0 + (s1 - s0) * k / samples;
    const Vector3 p = needle_point(X_EN, model, s);
    p_E.emplace_back(p.x(), p.y(), p.z());
    depth += rig.depth_m(eye, p) / (samples + 1);
  }
  std::vector<cv::Point2d> px;
  rig.project(eye, p_E, px);
  std::vector<cv::Point> pts;
  for (const auto& q : px) pts.push_back(fixed_point(to_supersampled(q)));
  const double width_px = rig.K(eye)(0, 0) * model.config().wire_diameter_m / depth;
  const int thickness = static_cast<int>(std::lround(std::max(2.0, width_px) * kSupersample));
  cv::polylines(image, pts, false, colour, thickness, cv::LINE_AA, kShift);
}

void render_eye(const StereoRig& rig, Eye eye, const NeedleModel& model, const Pose& X_EN,
                const SceneOptions& options, cv::Mat& out) {
  std::mt19937 rng(options.seed);  // same background texture seed in both eyes is fine
  out = background(rig.image_size(), rng, options);
  if (options.needle) {
    cv::Mat hi;
    cv::resize(out, hi, cv::Size(), kSupersample, kSupersample, cv::INTER_LINEAR);
    draw_arc(hi, rig, eye, model, X_EN, 0.0, 1.0, cv::Scalar(165, 168, 172));
    const double half = 0.5 * model.config().marker_band_length_m / model.config().arc_length_m;
    for (MarkerId id : kAllMarkers) {
      const double s = model.config().marker_arc_fractions[index_of(id)];
      draw_arc(hi, rig, eye, model, X_EN, s - half, s + half, cv::Scalar(55, 175, 60));
    }
    for (MarkerId id : kAllMarkers) {
      if (!options.occluded[index_of(id)]) continue;
      // A grey instrument shaft, 5 mm wide, coming radially from outside the needle and ending
      // just past the marker, drawn in 3D so that both eyes agree and no other marker is hit.
      const double s = model.config().marker_arc_fractions[index_of(id)];
      const Vector3 p = needle_point(X_EN, model, s) - Vector3(0.0, 0.0, 0.002);  // in front
      const Vector3 outward = (p - X_EN.translation()).normalized();
      const Vector3 c = p - 0.0015 * outward;
      const cv::Point2d a = rig.project(eye, c);
      const cv::Point2d b = rig.project(eye, Vector3(c + 0.03 * outward));
      const double width = rig.K(eye)(0, 0) * 0.005 / rig.depth_m(eye, c);
      cv::line(hi, fixed_point(to_supersampled(a)), fixed_point(to_supersampled(b)),
               cv::Scalar(105, 108, 112), static_cast<int>(std::lround(width * kSupersample)),
               cv::LINE_AA, kShift);
    }
    cv::resize(hi, out, out.size(), 0, 0, cv::INTER_AREA);
  }
  if (options.brightness != 1.0) out.convertTo(out, CV_8UC3, options.brightness);
  if (options.noise_std > 0.0) {
    cv::Mat noise(out.size(), CV_16SC3);
    cv::theRNG().state = options.seed * 7919ULL + (eye == Eye::kLeft ? 1ULL : 2ULL);
    cv::randn(noise, cv::Scalar::all(0), cv::Scalar::all(options.noise_std));
    cv::Mat wide;
    out.convertTo(wide, CV_16SC3);
    wide += noise;
    wide.convertTo(out, CV_8UC3);
  }
  if (options.blur_sigma_px > 0.0) {
    cv::GaussianBlur(out, out, cv::Size(0, 0), options.blur_sigma_px);
  }
}

}  // namespace

StereoRig load_test_rig() {
  return StereoRig::load(default_stereo_calibration_path(shipped_config_dir()), cv::Size(640, 480));
}

void render_scene(const StereoRig& rig, const NeedleModel& model, const Pose& X_EN,
                  const SceneOptions& options, cv::Mat& left, cv::Mat& right) {
  render_eye(rig, Eye::kLeft, model, X_EN, options, left);
  render_eye(rig, Eye::kRight, model, X_EN, options, right);
}

Pose needle_pose(const Vector3& centre_E, double tilt_x_rad, double tilt_y_rad, double spin_rad) {
  Pose X = Pose::Identity();
  X.linear() = (Eigen::AngleAxisd(tilt_x_rad, Vector3::UnitX()) *
                Eigen::AngleAxisd(tilt_y_rad, Vector3::UnitY()) *
                Eigen::AngleAxisd(3.14159265358979323846, Vector3::UnitX()) *
                Eigen::AngleAxisd(spin_rad, Vector3::UnitZ()))
                   .toRotationMatrix();
  X.translation() = centre_E;
  return X;
}

StereoFrame make_frame(const cv::Mat& left, const cv::Mat& right, std::uint64_t seq,
                       Timestamp stamp) {
  StereoFrame f;
  f.left = left;
  f.right = right;
  f.seq = seq;
  f.capture_stamp = stamp;
  f.left_source_stamp = f.right_source_stamp = stamp;
  f.left_index = f.right_index = static_cast<std::int64_t>(seq);
  return f;
}

}  // namespace needlepick::test
