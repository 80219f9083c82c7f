// The dynamic solids of a rendered frame (needle tube, cylinders, jaw boxes) in the left camera
// frame E, how each is drawn as shaded polygons for one eye (painter's algorithm), and the ray
// tests that give the ground-truth visibility of the markers. Internal to the renderer.
#pragma once

#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "core/frames.h"
#include "vision/stereo_rig.h"

namespace needlepick::sim_world {

/// Surface reflectance: diffuse albedo (BGR, [0, 1]) plus a Blinn-Phong highlight, and an
/// optional second, sharper lobe (the gloss of a clear coat). Specular weights are in units of
/// a white diffuser's brightness: a lobe of peak weight w adds w * light to every channel where
/// the normal bisects the light and view directions, so w > 1 saturates.
struct Material {
  cv::Vec3d albedo{0.5, 0.5, 0.5};
  double specular = 0.0;
  double shininess = 10.0;
  double gloss = 0.0;
  double gloss_shininess = 80.0;
};

struct SolidSet;

/// The endoscope's light and exposure, in E.
struct Lighting {
  Vector3 p_E_light = Vector3::Zero();
  /// 255 * light level * exposure gain.
  double scale = 255.0;
  double reference_distance_m = 0.08;
  double max_falloff = 2.5;
  /// Light scattered by the surroundings, as a fraction of the direct light.
  double ambient = 0.06;
  /// When set, needle and wrist-link (tool band) surfaces whose ray to the light passes through
  /// one of these solids (the wrist link's own excepted) get only the ambient light: cast
  /// shadows.
  const SolidSet* shadow_casters = nullptr;
};

/// Who a solid belongs to, for the visibility tests.
enum class Owner : std::uint8_t { kInstrument, kWristLink, kGrasper };

struct Cylinder {
  Vector3 a = Vector3::Zero();
  Vector3 b = Vector3::Zero();
  double radius = 0.001;
  Material material;
  /// Draw a flat cap at b (the free end) when it faces the eye.
  bool cap_b = false;
  Owner owner = Owner::kInstrument;
};

/// A box with its 8 corners: [0..3] at the proximal end, [4..7] at the distal end, in the same
/// order around the axis (tapered boxes allowed).
struct Box {
  std::array<Vector3, 8> corners;
  Material material;
  Owner owner = Owner::kInstrument;
};

/// One straight piece of the needle's wire.
struct TubeSegment {
  Vector3 p0 = Vector3::Zero();
  Vector3 p1 = Vector3::Zero();
  double radius = 0.00035;
  const Material* material = nullptr;
  /// Overlap the neighbour at that end (same material): hides anti-aliasing seams at joints.
  /// Off where the material changes, so that band ends stay exact.
  bool extend_start = true;
  bool extend_end = true;
  /// Brought forward in the painter's order by this much (painted bands: more than the depth
  /// step between neighbouring segments), so that a band is drawn after the plain wire next to
  /// it and wins the anti-aliased fringe at both of its ends, keeping its projection centred.
  /// Unit: m.
  double depth_bias_m = 0.0;
};

struct SolidSet {
  std::vector<Cylinder> cylinders;
  std::vector<Box> boxes;
  std::vector<TubeSegment> tube;
  void clear() {
    cylinders.clear();
    boxes.clear();
    tube.clear();
  }
};

/// Colour (BGR grey levels, before vignetting) of a surface point with normal n, seen from
/// p_E_eye; `lit` false: in shadow (ambient light only).
cv::Scalar shade(const Lighting& lighting, const Material& material, const Vector3& p_E,
                 const Vector3& n_E, const Vector3& p_E_eye, bool lit = true);

/// True when the segment from p_E_eye to p_E_target passes through a cylinder or box of
/// `solids` before reaching the target, ignoring solids owned by `*ignore` (nullptr: test all).
bool occluded(const SolidSet& solids, const Vector3& p_E_eye, const Vector3& p_E_target,
              const Owner* ignore);

/// Draws solids for one eye: builds shaded polygons in E, projects them through the rig in
/// one call, sorts the pieces far to near and fills them anti-aliased. Keeps its buffers.
class DrawList {
 public:
  /// Field of view bounds used to clip geometry before projection, in normalised image
  /// coordinates (x/z, y/z) of E, and the near plane. Unit: m for the near plane.
  struct Frustum {
    double x_min = -1.0;
    double x_max = 1.0;
    double y_min = -1.0;
    double y_max = 1.0;
    double z_near_m = 0.002;
  };

  void build(const SolidSet& solids, const Lighting& lighting, const Frustum& frustum,
             const Vector3& p_E_eye);
  /// Projects and fills into `canvas`; returns the bounding rectangle of everything drawn
  /// (clipped to the image, grown by the anti-aliasing margin), empty when nothing was.
  cv::Rect project(const StereoRig& rig, Eye eye, cv::Size image_size);
  void draw(cv::Mat& canvas) const;

 private:
  struct Poly {
    std::uint32_t first = 0;
    std::uint32_t count = 0;
    cv::Scalar colour;
  };
  struct Piece {
    double key = 0.0;  // distance of the piece's front from the eye; larger is drawn first
    std::uint32_t first_poly = 0;
    std::uint32_t poly_count = 0;
  };

  void begin_piece(double key);
  void add_poly(std::initializer_list<Vector3> points, const cv::Scalar& colour);
  void add_poly(const Vector3* points, std::size_t count, const cv::Scalar& colour);
  void add_cylinder(const Cylinder& c, const Lighting& lighting, const Frustum& frustum);
  void add_box(const Box& b, const Lighting& lighting, const Frustum& frustum);
  void add_tube(const TubeSegment& t, const Lighting& lighting, const Frustum& frustum);

  Vector3 eye_ = Vector3::Zero();
  std::vector<cv::Point3d> points_E_;
  std::vector<cv::Point2d> points_px_;
  std::vector<Poly> polys_;
  std::vector<Piece> pieces_;
  std::vector<std::uint32_t> order_;
  mutable std::vector<cv::Point> scratch_;
};

}  // namespace needlepick::sim_world
