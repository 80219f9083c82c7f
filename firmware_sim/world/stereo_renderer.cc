#include "firmware_sim/world/stereo_renderer.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>

#include "firmware_sim/world/render_raycast.h"
#include "firmware_sim/world/render_sensor.h"
#include "firmware_sim/world/render_solids.h"
#include "firmware_sim/world/stereo_renderer_impl.h"

namespace needlepick::sim_world {
namespace {

constexpr double kMaxFalloff = 2.5;  // light falloff clamp: nothing is lit brighter than this
constexpr double kFrustumWidening = 0.15;
// Reflectance of what is beyond the boards: the dark inside of a box trainer.
const cv::Vec3d kWorkspaceBackground{0.07, 0.065, 0.08};

// Surfaces. Neutral greys for the metal so that nothing but the markers is green and nothing
// but the tool band is blue.
Material metal() { return {{0.45, 0.45, 0.45}, 0.6, 24.0}; }
// Brushed rather than polished: a flat jaw face square to the light would otherwise saturate.
Material jaw_metal() { return {{0.40, 0.40, 0.40}, 0.3, 30.0}; }
Material instrument_shaft() { return {{0.10, 0.10, 0.11}, 0.35, 12.0}; }
Material wrist_link() { return {{0.38, 0.38, 0.40}, 0.7, 16.0}; }
Material grasper_shaft() { return {{0.07, 0.07, 0.07}, 0.3, 10.0}; }

cv::Vec3d to_vec(const AlbedoBgr& a) { return {a[0], a[1], a[2]}; }

// Peak weight of an energy-normalised Blinn-Phong lobe of reflectance `r` and exponent `s`,
// relative to a white diffuser: r * (s + 8) / 8 (Real-Time Rendering, 3rd ed., sec. 7.6).
double lobe_peak(double r, double s) { return r * (s + 8.0) / 8.0; }

// Planck's spectral radiance up to a constant, at wavelength `nm` and temperature `k`.
double planck(double nm, double k) {
  constexpr double kC2 = 1.4387769e7;  // second radiation constant h c / k_B, nm K
  const double l = nm;
  return 1.0 / (l * l * l * l * l * (std::exp(kC2 / (l * k)) - 1.0));
}

}  // namespace

cv::Vec3d white_balance_gains(double light_k, double balanced_k) {
  // Peaks of a Bayer colour filter array: blue, green, red (BGR order).
  constexpr std::array<double, 3> kChannelNm{460.0, 540.0, 610.0};
  cv::Vec3d g;
  for (int c = 0; c < 3; ++c) {
    g[c] = planck(kChannelNm[static_cast<std::size_t>(c)], light_k) /
           planck(kChannelNm[static_cast<std::size_t>(c)], balanced_k);
  }
  const double lowest = std::min({g[0], g[1], g[2]});
  return g / lowest;
}

RenderState render_state(const SceneSnapshot& snapshot, const Pose& X_WE) {
  const Pose X_EW = X_WE.inverse();
  RenderState s;
  s.stamp = snapshot.stamp;
  s.X_EN = X_EW * snapshot.X_WN;
  s.X_EG = X_EW * snapshot.X_WG;
  InstrumentInView inst;
  inst.X_ET = X_EW * snapshot.X_WT;
  inst.p_E_wrist = X_EW * snapshot.p_W_wrist;
  inst.p_E_rcm = X_EW * snapshot.p_W_rcm;
  inst.jaw_angle_rad = snapshot.jaw_angle_rad;
  s.instrument = inst;
  return s;
}

RenderState render_state(const Scene& scene) {
  return render_state(scene.snapshot(), scene.X_WE());
}

StereoRig rig_for_resolution(const StereoRig& rig, cv::Size size) {
  const cv::Size old = rig.image_size();
  if (size == old) return rig;
  if (size.width <= 0 || size.height <= 0) {
    throw std::invalid_argument("rig_for_resolution: size must be positive");
  }
  const double s = static_cast<double>(size.width) / old.width;
  const double dy = 0.5 * (size.height - old.height * s);
  const auto scaled = [&](const cv::Matx33d& K) {
    cv::Matx33d k = K;
    k(0, 0) *= s;
    k(0, 1) *= s;
    k(1, 1) *= s;
    // Pixel centres sit at integers, so the image edge is at -0.5.
    k(0, 2) = (K(0, 2) + 0.5) * s - 0.5;
    k(1, 2) = (K(1, 2) + 0.5) * s - 0.5 + dy;
    return k;
  };
  return StereoRig(scaled(rig.K1()), rig.D1(), scaled(rig.K2()), rig.D2(), rig.R_FE(), rig.t_FE(),
                   size);
}

void StereoRenderer::Impl::rebuild() {
  const cv::Size size = rig.image_size();
  const Pose X_FE = rig.X_FE();
  eyes[0].X_CE = Pose::Identity();
  eyes[1].X_CE = X_FE;
  eyes[0].p_E_eye = Vector3::Zero();
  eyes[1].p_E_eye = X_FE.inverse().translation();
  // The light guide sits between the two lenses.
  p_E_light = 0.5 * (eyes[0].p_E_eye + eyes[1].p_E_eye);
  const double gain = config.lighting.light_level_percent / 100.0 * config.lighting.exposure_gain;
  lighting.p_E_light = p_E_light;
  lighting.scale = 255.0 * gain;
  lighting.reference_distance_m = config.lighting.reference_distance_m;
  lighting.max_falloff = kMaxFalloff;

  lighting.shadow_casters = config.instrument_effects.shadows ? &solids : nullptr;
  const AppearanceConfig& look = config.appearance;
  metal_material = metal();
  metal_material.specular = lobe_peak(look.steel_reflectance, look.steel_shininess);
  metal_material.shininess = look.steel_shininess;
  jaw_material = jaw_metal();
  shaft_material = instrument_shaft();
  wrist_material = wrist_link();
  grasper_shaft_material = grasper_shaft();
  // Paint: a broad sheen plus the clear binder's gloss.
  const double gloss = lobe_peak(look.marker_gloss, look.marker_gloss_shininess);
  marker_material = {to_vec(look.marker_albedo), 0.12, 8.0, gloss, look.marker_gloss_shininess};
  tool_band_material = {to_vec(look.tool_marker_albedo), 0.15, 8.0, gloss,
                        look.marker_gloss_shininess};

  double x_min = 0.0;
  double x_max = 0.0;
  double y_min = 0.0;
  double y_max = 0.0;
  const Pose X_EW = scene.camera.X_WE.inverse();
  for (std::size_t e = 0; e < 2; ++e) {
    EyeState& eye = eyes[e];
    const Eye which = e == 0 ? Eye::kLeft : Eye::kRight;
    eye.rays = std::make_unique<EyeRays>(rig, which);
    for (int i = 0; i <= 16; ++i) {
      const double f = i / 16.0;
      for (const cv::Point2d& p :
           {cv::Point2d(f * size.width, -0.5), cv::Point2d(f * size.width, size.height - 0.5),
            cv::Point2d(-0.5, f * size.height), cv::Point2d(size.width - 0.5, f * size.height)}) {
        const cv::Vec2d r = eye.rays->at(p.x, p.y);
        x_min = std::min(x_min, r[0]);
        x_max = std::max(x_max, r[0]);
        y_min = std::min(y_min, r[1]);
        y_max = std::max(y_max, r[1]);
      }
    }
    const cv::Matx33d& K = rig.K(which);
    SensorParams sensor;
    sensor.vignetting = config.lighting.vignetting;
    sensor.read_noise_std = config.sensor.noise_std;
    sensor.blur_sigma_px = config.sensor.blur_sigma_px;
    sensor.shot_grey_per_electron =
        config.sensor.full_well_electrons > 0.0
            ? config.lighting.exposure_gain * 255.0 / config.sensor.full_well_electrons
            : 0.0;
    sensor.channel_gain = white_balance_gains(config.lighting.light_colour_temperature_k,
                                              config.lighting.white_balance_k);
    eye.sensor.configure(size, cv::Point2d(K(0, 2), K(1, 2)), sensor, mix_bits(seed + 0x51ed + e));
    eye.lists.resize(static_cast<std::size_t>(config.sensor.max_motion_subframes));
    std::vector<RayBoard> boards;
    for (const WorkspacePlane& plane : workspace.planes_W()) {
      RayBoard b;
      b.X_CP = eye.X_CE * X_EW * plane.X_AB;
      b.u_max_m = plane.width_m;
      b.v_max_m = plane.height_m;
      b.square_m = plane.square_size_m;
      boards.push_back(b);
    }
    RayLight light;
    light.p_C_light = eye.X_CE * p_E_light;
    light.reference_distance_m = config.lighting.reference_distance_m;
    light.max_falloff = kMaxFalloff;
    light.gain = gain;
    raycast_boards(*eye.rays, boards, light, kWorkspaceBackground * (255.0 * gain),
                   config.quality.supersampling, eye.background);
    eye.sensor.set_background(eye.background);
    eye.background.copyTo(eye.canvas);
  }
  const double wx = kFrustumWidening * (x_max - x_min);
  const double wy = kFrustumWidening * (y_max - y_min);
  frustum.x_min = x_min - wx;
  frustum.x_max = x_max + wx;
  frustum.y_min = y_min - wy;
  frustum.y_max = y_max + wy;
  frustum.z_near_m = 0.002;
}

void StereoRenderer::Impl::render_eye(Eye which, std::int64_t frame_index, int subframes,
                                      cv::Mat& out) {
  EyeState& eye = eyes[static_cast<std::size_t>(which)];
  const cv::Size size = rig.image_size();
  cv::Rect dirty;
  for (int m = 0; m < subframes; ++m) {
    dirty |= eye.lists[static_cast<std::size_t>(m)].project(rig, which, size);
  }
  const cv::Rect restore = eye.sensor.restore_rect(dirty);
  if (subframes == 1) {
    if (!restore.empty()) eye.background(restore).copyTo(eye.canvas(restore));
    eye.lists.front().draw(eye.canvas);
  } else if (!restore.empty()) {
    // Motion blur: the exposure integrates the sub-frames (a box filter in time).
    eye.accumulator.create(size, CV_16UC3);
    cv::Mat acc = eye.accumulator(restore);
    acc.setTo(cv::Scalar::all(0));
    for (int m = 0; m < subframes; ++m) {
      eye.background(restore).copyTo(eye.canvas(restore));
      eye.lists[static_cast<std::size_t>(m)].draw(eye.canvas);
      cv::add(acc, eye.canvas(restore), acc, cv::noArray(), CV_16U);
    }
    acc.convertTo(eye.canvas(restore), CV_8U, 1.0 / subframes);
  }
  eye.sensor.expose(eye.canvas, dirty, noise_key(frame_index, which, 0), out);
  if (config.compression.jpeg) {
    // The capture path's compression, per eye: baseline JPEG, 4:2:0.
    cv::imencode(".jpg", out, eye.jpeg_bytes,
                 {cv::IMWRITE_JPEG_QUALITY, config.compression.jpeg_quality});
    cv::imdecode(eye.jpeg_bytes, cv::IMREAD_COLOR, &out);
  }
}

namespace {

Pose interpolate(const Pose& a, const Pose& b, double u) {
  const Eigen::Quaterniond qa(a.linear());
  const Eigen::Quaterniond qb(b.linear());
  Pose p = Pose::Identity();
  p.linear() = qa.slerp(u, qb).toRotationMatrix();
  p.translation() = (1.0 - u) * a.translation() + u * b.translation();
  return p;
}

// The state at u in [0, 1] between `a` (0) and `b` (1); solids absent from either are b's.
RenderState interpolate(const RenderState& a, const RenderState& b, double u) {
  RenderState s = b;
  if (a.X_EN && b.X_EN) s.X_EN = interpolate(*a.X_EN, *b.X_EN, u);
  if (a.X_EG && b.X_EG) s.X_EG = interpolate(*a.X_EG, *b.X_EG, u);
  if (a.instrument && b.instrument) {
    const InstrumentInView& p = *a.instrument;
    const InstrumentInView& q = *b.instrument;
    InstrumentInView& r = *s.instrument;
    r.X_ET = interpolate(p.X_ET, q.X_ET, u);
    r.p_E_rcm = (1.0 - u) * p.p_E_rcm + u * q.p_E_rcm;
    r.p_E_wrist = (1.0 - u) * p.p_E_wrist + u * q.p_E_wrist;
    r.jaw_angle_rad = (1.0 - u) * p.jaw_angle_rad + u * q.jaw_angle_rad;
  }
  return s;
}

// Points that move with each solid, for the size of the motion in the image.
void motion_points(const RenderState& s, double jaw_length_m, std::vector<Vector3>& out) {
  out.clear();
  if (s.X_EN) {
    for (const double x : {-0.013, 0.0, 0.013}) out.push_back(*s.X_EN * Vector3(x, 0.0, 0.0));
    out.push_back(*s.X_EN * Vector3(0.0, 0.013, 0.0));
  }
  if (s.X_EG) out.push_back(s.X_EG->translation());
  if (s.instrument) {
    out.push_back(s.instrument->X_ET.translation());
    out.push_back(s.instrument->X_ET * Vector3(0.0, 0.0, -jaw_length_m));
    out.push_back(s.instrument->p_E_wrist);
  }
}

}  // namespace

int StereoRenderer::Impl::plan_motion(const RenderState& state, std::int64_t frame_index) {
  substates.clear();
  const double exposure_s = config.sensor.exposure_time_s;
  const bool follows = frame_index == previous_index + 1;
  const double dt_s = to_seconds(state.stamp - previous.stamp);
  int subframes = 1;
  // Only between consecutive frames, less than half a second apart: the motion over the
  // exposure is the motion since the last frame, scaled to the exposure (constant velocity).
  if (exposure_s > 0.0 && follows && dt_s > 0.0 && dt_s <= 0.5) {
    const double f = std::min(1.0, exposure_s / dt_s);
    const RenderState open = interpolate(previous, state, 1.0 - f);
    std::vector<Vector3> a;
    std::vector<Vector3> b;
    const double jaw = scene.instrument.jaw.length_m;
    motion_points(open, jaw, a);
    motion_points(state, jaw, b);
    double motion_px = 0.0;
    if (a.size() == b.size()) {
      const double fx = rig.K1()(0, 0);
      for (std::size_t i = 0; i < a.size(); ++i) {
        const double z = std::max(0.01, std::min(a[i].z(), b[i].z()));
        motion_px = std::max(motion_px, fx * (a[i] - b[i]).norm() / z);
      }
    }
    // One sub-frame per 2 px of the fastest motion (the marker bands are 4-5 px wide, so the
    // steps blend into a smooth smear after the optical blur).
    subframes = std::clamp(static_cast<int>(std::ceil(motion_px / 2.0)) + 1, 1,
                           config.sensor.max_motion_subframes);
    for (int m = 0; m + 1 < subframes; ++m) {
      substates.push_back(interpolate(open, state, static_cast<double>(m) / (subframes - 1)));
    }
  }
  substates.push_back(state);
  previous = state;
  previous_index = frame_index;
  return subframes;
}

void StereoRenderer::Impl::render(const RenderState& state, std::int64_t frame_index, cv::Mat& left,
                                  cv::Mat& right, RenderTruth& truth) {
  const int subframes = plan_motion(state, frame_index);
  for (int m = 0; m < subframes; ++m) {
    // The last sub-frame is the frame's own state, whose solids give the ground truth.
    build_solids(substates[static_cast<std::size_t>(m)]);
    for (std::size_t e = 0; e < 2; ++e) {
      eyes[e].lists[static_cast<std::size_t>(m)].build(solids, lighting, frustum, eyes[e].p_E_eye);
    }
  }
  fill_truth(state, frame_index, truth);
  render_eye(Eye::kLeft, frame_index, subframes, left);
  render_eye(Eye::kRight, frame_index, subframes, right);
}

StereoRenderer::StereoRenderer(const SceneConfig& scene, StereoRig rig, RendererConfig config,
                               std::uint64_t seed)
    : impl_(std::make_unique<Impl>(scene, std::move(rig), config, seed)) {}

StereoRenderer::~StereoRenderer() = default;

const StereoRig& StereoRenderer::rig() const { return impl_->rig; }
const RendererConfig& StereoRenderer::config() const { return impl_->config; }
cv::Size StereoRenderer::image_size() const { return impl_->rig.image_size(); }

void StereoRenderer::set_config(const RendererConfig& config) {
  validate(config);
  impl_->config = config;
  impl_->rebuild();
}

void StereoRenderer::set_rig(const StereoRig& rig) {
  impl_->rig = rig;
  impl_->rebuild();
}

void StereoRenderer::render(const RenderState& state, std::int64_t frame_index, cv::Mat& left,
                            cv::Mat& right, RenderTruth& truth) {
  impl_->render(state, frame_index, left, right, truth);
}

void StereoRenderer::render_chessboard(const ChessboardSpec& board, const Pose& X_EB,
                                       std::int64_t frame_index, cv::Mat& left, cv::Mat& right,
                                       ChessboardTruth& truth) {
  if (board.cols < 2 || board.rows < 2 || !(board.square_m > 0.0) ||
      !(board.border_squares >= 0.0)) {
    throw std::invalid_argument(
        "render_chessboard: need at least 2x2 inner corners, a positive square and border >= 0");
  }
  Impl& im = *impl_;
  const double s = board.square_m;
  truth.object_points.clear();
  truth.p_E_corners.clear();
  for (int j = 0; j < board.rows; ++j) {
    for (int i = 0; i < board.cols; ++i) {
      truth.object_points.emplace_back(static_cast<float>(i * s), static_cast<float>(j * s), 0.0F);
      truth.p_E_corners.push_back(X_EB * Vector3(i * s, j * s, 0.0));
    }
  }
  const double gain =
      im.config.lighting.light_level_percent / 100.0 * im.config.lighting.exposure_gain;
  const cv::Size size = im.rig.image_size();
  for (std::size_t e = 0; e < 2; ++e) {
    const Eye which = e == 0 ? Eye::kLeft : Eye::kRight;
    Impl::EyeState& eye = im.eyes[e];
    im.board_list.resize(1);
    RayBoard& b = im.board_list.front();
    b.X_CP = eye.X_CE * X_EB;
    b.u_min_m = -s;
    b.u_max_m = board.cols * s;
    b.v_min_m = -s;
    b.v_max_m = board.rows * s;
    b.square_m = s;
    b.border_m = board.border_squares * s;
    b.dark_albedo = board.dark_albedo;
    b.light_albedo = board.light_albedo;
    b.border_albedo = board.light_albedo;
    RayLight light;
    light.p_C_light = eye.X_CE * im.p_E_light;
    light.reference_distance_m = im.config.lighting.reference_distance_m;
    light.max_falloff = kMaxFalloff;
    light.gain = gain;
    raycast_boards(*eye.rays, im.board_list, light, cv::Vec3d::all(board.background_grey),
                   im.config.quality.supersampling, im.board_canvas);
    eye.sensor.expose_full(im.board_canvas, im.noise_key(frame_index, which, 0xca1b),
                           e == 0 ? left : right);
    std::vector<cv::Point3d> p;
    p.reserve(truth.p_E_corners.size());
    for (const Vector3& c : truth.p_E_corners) p.emplace_back(c.x(), c.y(), c.z());
    im.rig.project(which, p, truth.corners_px[e]);
    bool inside = true;
    for (std::size_t k = 0; k < p.size(); ++k) {
      const cv::Point2d& q = truth.corners_px[e][k];
      const Vector3 c(p[k].x, p[k].y, p[k].z);
      inside = inside && im.rig.depth_m(which, c) > 0.0 && q.x >= 2.0 && q.y >= 2.0 &&
               q.x <= size.width - 3.0 && q.y <= size.height - 3.0;
    }
    truth.all_corners_in_image[e] = inside;
  }
}

}  // namespace needlepick::sim_world
