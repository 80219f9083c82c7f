// Helpers shared by the renderer tests: the shipped camera, a still scene, instrument poses
// and an independent colour segmentation (plain HSV thresholds and connected components, not
// the vision library's detector, so that the renderer is checked against something simple).
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "support/shipped_config.h"
#include "vision/stereo_rig.h"

namespace needlepick::sim_world::testing {

inline StereoRig shipped_rig() {
  return StereoRig::load(default_camera_calibration_path(shipped_config_dir()));
}

inline SceneConfig still_scene_config() {
  SceneConfig c;
  c.assistant.script = MotionScript::kHold;
  c.assistant.tremor.enabled = false;
  return c;
}

/// A clean image: the ideal camera (make_ideal), no noise or blur (for exact comparisons).
inline RendererConfig clean_config() {
  RendererConfig c;
  make_ideal(c);
  c.sensor.noise_std = 0.0;
  c.sensor.blur_sigma_px = 0.0;
  return c;
}

/// The scene's needle and grasper, no instrument.
inline RenderState needle_only(const Scene& scene) {
  RenderState s = render_state(scene);
  s.instrument.reset();
  return s;
}

/// An instrument in E whose shaft runs along `dir_E` and ends (wrist) at p_E_wrist, jaws
/// straight on, opened by `jaw_rad`.
inline InstrumentInView instrument_along(const Vector3& p_E_wrist, const Vector3& dir_E,
                                         double jaw_rad, double jaw_length_m) {
  InstrumentInView inst;
  const Vector3 z = dir_E.normalized();
  Vector3 x = z.cross(Vector3::UnitZ());
  if (x.norm() < 1e-6) x = z.cross(Vector3::UnitX());
  x.normalize();
  inst.X_ET.linear().col(0) = x;
  inst.X_ET.linear().col(1) = z.cross(x);
  inst.X_ET.linear().col(2) = z;
  inst.X_ET.translation() = p_E_wrist + (0.0091 + jaw_length_m) * z;
  inst.p_E_wrist = p_E_wrist;
  inst.p_E_rcm = p_E_wrist - 0.15 * z;
  inst.jaw_angle_rad = jaw_rad;
  return inst;
}

struct Blob {
  cv::Point2d centroid;
  int area = 0;
};

/// Pixels with hue in [hue_min_deg, hue_max_deg] (0-360), saturation >= 0.3 and value >= 0.1.
inline cv::Mat hue_mask(const cv::Mat& bgr, double hue_min_deg, double hue_max_deg) {
  cv::Mat hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  cv::Mat mask;
  cv::inRange(hsv, cv::Scalar(hue_min_deg / 2.0, 0.3 * 255.0, 0.1 * 255.0),
              cv::Scalar(hue_max_deg / 2.0, 255.0, 255.0), mask);
  return mask;
}

inline cv::Mat green_mask(const cv::Mat& bgr) { return hue_mask(bgr, 80.0, 160.0); }
inline cv::Mat blue_mask(const cv::Mat& bgr) { return hue_mask(bgr, 190.0, 250.0); }

/// Connected components of `mask` with at least `min_area` pixels.
inline std::vector<Blob> blobs(const cv::Mat& mask, int min_area = 4) {
  cv::Mat labels;
  cv::Mat stats;
  cv::Mat centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  std::vector<Blob> out;
  for (int i = 1; i < n; ++i) {
    const int area = stats.at<int>(i, cv::CC_STAT_AREA);
    if (area < min_area) continue;
    out.push_back({cv::Point2d(centroids.at<double>(i, 0), centroids.at<double>(i, 1)), area});
  }
  return out;
}

/// Distance from `p` to the nearest blob centroid (infinity without blobs).
inline double nearest_blob(const std::vector<Blob>& found, const cv::Point2d& p) {
  double best = std::numeric_limits<double>::infinity();
  for (const Blob& b : found) best = std::min(best, cv::norm(b.centroid - p));
  return best;
}

}  // namespace needlepick::sim_world::testing
