#include "firmware_sim/world/stereo_renderer.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>

#include "firmware_sim/world/render_raycast.h"
#include "firmware_sim/world/render_sensor.h"
#include "firmware_sim/world/render_solids.h"

namespace needlepick::firmware_sim {
namespace {

constexpr int kBandSamples = 9;         // visibility samples along each marker band
constexpr int kToolAxialSamples = 5;    // visibility samples of the tool band: along the shaft
constexpr int kToolAngularSamples = 5;  // ... and around its camera-facing half
constexpr int kJawPieces = 3;           // painter's pieces per jaw finger
constexpr double kMaxFalloff = 2.5;     // light falloff clamp: nothing is lit brighter than this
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

namespace {

// Pieces of one jaw finger hinged at `hinge`, running along `dir`, `width` wide across `across`
// and `thickness` thick along `out` (from its inner face outwards), both tapering to 60 % at
// the tip.
void add_finger(SolidSet& solids, const Vector3& hinge, const Vector3& dir, const Vector3& across,
                const Vector3& out, double length, double width, double thickness,
                const Material& material, Owner owner) {
  const auto section = [&](double s, std::size_t first, Box& box) {
    const double taper = 1.0 - 0.4 * s / length;
    const Vector3 c = hinge + s * dir;
    const Vector3 w = 0.5 * width * taper * across;
    const Vector3 t = thickness * taper * out;
    box.corners[first + 0] = c - w;
    box.corners[first + 1] = c + w;
    box.corners[first + 2] = c + w + t;
    box.corners[first + 3] = c - w + t;
  };
  for (int k = 0; k < kJawPieces; ++k) {
    Box box;
    box.material = material;
    box.owner = owner;
    section(length * k / kJawPieces, 0, box);
    section(length * (k + 1) / kJawPieces, 4, box);
    solids.boxes.push_back(box);
  }
}

bool in_image(const cv::Point2d& p, cv::Size size) {
  return p.x >= -0.5 && p.y >= -0.5 && p.x < size.width - 0.5 && p.y < size.height - 0.5;
}

}  // namespace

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

void StereoRenderer::Impl::build_solids(const RenderState& state) {
  solids.clear();
  tool_band_drawn = false;
  if (state.X_EN) {
    const Pose& X_EN = *state.X_EN;
    const double L = needle.arc_length();
    const int n = config.quality.needle_segments;
    breaks.clear();
    for (int k = 0; k <= n; ++k) breaks.push_back(L * k / n);
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      const MarkerBand band = needle.marker_band(static_cast<MarkerId>(m));
      breaks.push_back(band.s_begin_m);
      breaks.push_back(band.s_end_m);
    }
    std::sort(breaks.begin(), breaks.end());
    breaks.erase(std::unique(breaks.begin(), breaks.end(),
                             [](double a, double b) { return std::abs(a - b) < 1e-9; }),
                 breaks.end());
    for (std::size_t k = 0; k + 1 < breaks.size(); ++k) {
      const double s_mid = 0.5 * (breaks[k] + breaks[k + 1]);
      const Material* material = &metal_material;
      for (std::size_t m = 0; m < kMarkerCount; ++m) {
        const MarkerBand band = needle.marker_band(static_cast<MarkerId>(m));
        if (s_mid >= band.s_begin_m && s_mid <= band.s_end_m) material = &marker_material;
      }
      TubeSegment t;
      t.p0 = X_EN * needle.point(breaks[k]);
      t.p1 = X_EN * needle.point(breaks[k + 1]);
      t.radius = needle.wire_radius();
      t.material = material;
      if (material == &marker_material) t.depth_bias_m = needle.wire_radius() + L / n;
      if (!solids.tube.empty() && solids.tube.back().material != material) {
        solids.tube.back().extend_end = false;
        t.extend_start = false;
      }
      solids.tube.push_back(t);
    }
  }
  const double jaw_thickness = config.appearance.jaw_thickness_m;
  if (state.X_EG) {
    const AssistantGrasperConfig& g = scene.grasper;
    const Pose& X_EG = *state.X_EG;
    const Vector3 x = X_EG.linear().col(0);
    const Vector3 y = X_EG.linear().col(1);
    const Vector3 z = X_EG.linear().col(2);
    const Vector3 hinge = X_EG * Vector3(0.0, 0.0, -g.jaw_length_m);
    Cylinder shaft;
    shaft.a = hinge - g.shaft_length_m * z;
    shaft.b = hinge;
    shaft.radius = g.shaft_radius_m;
    shaft.material = grasper_shaft_material;
    shaft.cap_b = true;
    shaft.owner = Owner::kGrasper;
    solids.cylinders.push_back(shaft);
    // Closed on the wire: the inner faces rest on it.
    const double r = needle.wire_radius();
    for (const double side : {1.0, -1.0}) {
      add_finger(solids, hinge + side * r * y, z, x, side * y, g.jaw_length_m, g.jaw_width_m,
                 jaw_thickness, jaw_material, Owner::kGrasper);
    }
  }
  if (state.instrument) {
    const InstrumentInView& inst = *state.instrument;
    const JawConfig& jaw = scene.instrument.jaw;
    const Vector3 x = inst.X_ET.linear().col(0);
    const Vector3 y = inst.X_ET.linear().col(1);
    const Vector3 z = inst.X_ET.linear().col(2);
    const Vector3 hinge = inst.X_ET * Vector3(0.0, 0.0, -jaw.length_m);
    p_E_rcm = inst.p_E_rcm;
    const Vector3 shaft_v = inst.p_E_wrist - inst.p_E_rcm;
    if (shaft_v.norm() > 1e-6) {
      Cylinder shaft;
      shaft.a = inst.p_E_rcm;
      shaft.b = inst.p_E_wrist;
      shaft.radius = scene.instrument.shaft_radius_m;
      shaft.material = shaft_material;
      shaft.cap_b = true;
      shaft.owner = Owner::kInstrument;
      solids.cylinders.push_back(shaft);
    }
    // The wrist link, with the tool band around its middle.
    const Vector3 link_v = hinge - inst.p_E_wrist;
    const double link_len = link_v.norm();
    tool_axis_E = link_len > 1e-9 ? Vector3(link_v / link_len) : inst.X_ET.linear().col(2);
    p_E_tool_centre = inst.p_E_wrist + 0.5 * link_v;
    tool_band_half_m = 0.5 * std::min(config.appearance.tool_marker_length_m, link_len);
    if (link_len > 1e-6) {
      Cylinder w;
      w.radius = config.appearance.wrist_radius_m;
      w.material = wrist_material;
      w.owner = Owner::kWristLink;
      if (config.appearance.tool_marker) {
        tool_band_drawn = true;
        const Vector3 b0 = p_E_tool_centre - tool_band_half_m * tool_axis_E;
        const Vector3 b1 = p_E_tool_centre + tool_band_half_m * tool_axis_E;
        w.a = inst.p_E_wrist;
        w.b = b0;
        solids.cylinders.push_back(w);
        w.a = b0;
        w.b = b1;
        w.material = tool_band_material;
        solids.cylinders.push_back(w);
        w.a = b1;
        w.material = wrist_material;
      } else {
        w.a = inst.p_E_wrist;
      }
      w.b = hinge;
      solids.cylinders.push_back(w);
    }
    // A negative jaw angle squeezes harder; the fingers stay closed.
    const double half = 0.5 * std::max(0.0, inst.jaw_angle_rad);
    for (const double side : {1.0, -1.0}) {
      const Vector3 dir = std::cos(half) * z + side * std::sin(half) * y;
      const Vector3 out = side * (std::cos(half) * y - side * std::sin(half) * z);
      add_finger(solids, hinge, dir, x, out, jaw.length_m, jaw.width_m, jaw_thickness, jaw_material,
                 Owner::kInstrument);
    }
  }
}

void StereoRenderer::Impl::fill_truth(const RenderState& state, std::int64_t frame_index,
                                      RenderTruth& truth) {
  truth.stamp = state.stamp;
  truth.frame_index = frame_index;
  truth.needle_present = state.X_EN.has_value();
  truth.X_EN = state.X_EN.value_or(Pose::Identity());
  truth.p_E_markers = needle.marker_centres(truth.X_EN);
  truth.grasper_present = state.X_EG.has_value();
  truth.X_EG = state.X_EG.value_or(Pose::Identity());
  truth.instrument_present = state.instrument.has_value();
  truth.X_ET = state.instrument ? state.instrument->X_ET : Pose::Identity();
  truth.jaw_angle_rad = state.instrument ? state.instrument->jaw_angle_rad : 0.0;
  truth.p_E_tool_marker = state.instrument ? p_E_tool_centre : Vector3::Zero();

  const cv::Size size = rig.image_size();
  const Owner band_owner = Owner::kWristLink;
  for (std::size_t e = 0; e < 2; ++e) {
    const Eye which = e == 0 ? Eye::kLeft : Eye::kRight;
    const Vector3& eye = eyes[e].p_E_eye;
    truth_points.clear();
    const auto push = [this](const Vector3& p) { truth_points.emplace_back(p.x(), p.y(), p.z()); };
    // Layout: marker centres, band samples, tool tip, tool band centre, tool band samples.
    for (const Vector3& p : truth.p_E_markers) push(p);
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      const MarkerBand band = needle.marker_band(static_cast<MarkerId>(m));
      for (int k = 0; k < kBandSamples; ++k) {
        const double s =
            band.s_begin_m + (band.s_end_m - band.s_begin_m) * (k + 0.5) / kBandSamples;
        const Vector3 p = truth.X_EN * needle.point(s);
        const Vector3 t = truth.X_EN.linear() * needle.tangent(s);
        Vector3 w = eye - p;
        w -= w.dot(t) * t;
        // The point of the wire's surface that faces the eye.
        push(p + needle.wire_radius() * w.normalized());
      }
    }
    push(truth.X_ET.translation());
    push(truth.p_E_tool_marker);
    const double band_r = config.appearance.wrist_radius_m;
    for (int i = 0; i < kToolAxialSamples; ++i) {
      const double s = tool_band_half_m * (-1.0 + 2.0 * (i + 0.5) / kToolAxialSamples);
      const Vector3 c = p_E_tool_centre + s * tool_axis_E;
      Vector3 u = eye - c;
      u -= u.dot(tool_axis_E) * tool_axis_E;
      u.normalize();
      const Vector3 v = tool_axis_E.cross(u);
      for (int j = 0; j < kToolAngularSamples; ++j) {
        const double th = (-1.0 + 2.0 * (j + 0.5) / kToolAngularSamples) * 0.9;
        push(c + band_r * (std::cos(th) * u + std::sin(th) * v));
      }
    }
    rig.project(which, truth_points, truth_px);
    EyeTruth& et = truth.eyes[e];
    std::size_t k = 0;
    for (std::size_t m = 0; m < kMarkerCount; ++m) et.marker_px[m] = truth_px[k++];
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      int visible = 0;
      for (int i = 0; i < kBandSamples; ++i, ++k) {
        if (!truth.needle_present) continue;
        const cv::Point3d& q = truth_points[k];
        const Vector3 p(q.x, q.y, q.z);
        if (rig.depth_m(which, p) > 0.0 && in_image(truth_px[k], size) &&
            !occluded(solids, eye, p, nullptr)) {
          ++visible;
        }
      }
      et.marker_visibility[m] = static_cast<double>(visible) / kBandSamples;
    }
    et.tool_tip_px = truth_px[k];
    et.tool_tip_in_image = truth.instrument_present &&
                           rig.depth_m(which, truth.X_ET.translation()) > 0.0 &&
                           in_image(truth_px[k], size);
    ++k;
    et.tool_marker_px = truth_px[k++];
    int visible = 0;
    for (int i = 0; i < kToolAxialSamples * kToolAngularSamples; ++i, ++k) {
      if (!tool_band_drawn) continue;
      const cv::Point3d& q = truth_points[k];
      const Vector3 p(q.x, q.y, q.z);
      if (rig.depth_m(which, p) > 0.0 && in_image(truth_px[k], size) &&
          !occluded(solids, eye, p, &band_owner)) {
        ++visible;
      }
    }
    et.tool_marker_visibility =
        static_cast<double>(visible) / (kToolAxialSamples * kToolAngularSamples);
  }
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

}  // namespace needlepick::firmware_sim
