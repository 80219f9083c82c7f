// What the renderer draws: the scene's state as solids (boards, needle and markers, instrument
// and tool band, the assistant's grasper) and each frame's ground truth (marker and tool-band
// pixels and their visibility).
#include <algorithm>
#include <cmath>

#include "firmware_sim/world/stereo_renderer_impl.h"

namespace needlepick::sim_world {
namespace {

constexpr int kBandSamples = 9;         // visibility samples along each marker band
constexpr int kToolAxialSamples = 5;    // visibility samples of the tool band: along the shaft
constexpr int kToolAngularSamples = 5;  // ... and around its camera-facing half
constexpr int kJawPieces = 3;           // painter's pieces per jaw finger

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

}  // namespace needlepick::sim_world
