#include "firmware_sim/world/render_solids.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <opencv2/imgproc.hpp>

namespace needlepick::sim_world {
namespace {

constexpr int kShift = 4;  // sub-pixel bits of the polygon vertices (1/16 px)
constexpr double kShiftScale = 1 << kShift;
constexpr double kMax_px = 1e5;  // guards int overflow of the fixed-point vertices
constexpr int kCapSides = 12;

// Nested bands of a shaded cylinder, from the full silhouette inwards: each band spans
// |theta| <= extent * phi about the surface line facing the eye (phi: the silhouette angle) and
// is shaded with the normal at shade_at * phi. Drawing them nested (rather than side by side)
// means anti-aliased edges blend with the band beneath, never with the background.
struct Band {
  double extent;
  double shade_at;
};
constexpr std::array<Band, 4> kCylinderBands{{{1.0, 0.85}, {0.7, 0.55}, {0.4, 0.25}, {0.15, 0.0}}};
// The wire: body, shoulder and a narrow core about the line facing the eye, where the glint of a
// co-located light sits (a Blinn-Phong exponent of 60 halves within 9 deg of the mirror
// normal; the core spans +-8 deg).
constexpr std::array<Band, 3> kTubeBands{{{1.0, 0.6}, {0.4, 0.25}, {0.09, 0.0}}};
// Overlap of a tube segment's bands into its neighbours, as fractions of its length. The inner
// bands overlap more, so that a neighbour's body drawn later never leaves a dark notch across
// the highlight.
constexpr std::array<double, 3> kTubeOverlap{0.1, 0.15, 0.2};

// Liang-Barsky clipping of a + t (b - a), t in [0, 1], against half-spaces m.p + c >= 0.
bool clip_segment(const Vector3& a, const Vector3& b, const DrawList::Frustum& f, double margin,
                  double& t0, double& t1) {
  t0 = 0.0;
  t1 = 1.0;
  const auto clip = [&](const Vector3& m, double c) {
    const double fa = m.dot(a) + c;
    const double fb = m.dot(b) + c;
    if (fa < 0.0 && fb < 0.0) return false;
    if (fa >= 0.0 && fb >= 0.0) return true;
    const double t = fa / (fa - fb);
    if (fa < 0.0) {
      t0 = std::max(t0, t);
    } else {
      t1 = std::min(t1, t);
    }
    return t0 <= t1;
  };
  const auto side = [&](double nx, double ny, double bound) {
    // n.x * x + n.y * y <= bound * z, widened by the margin.
    const Vector3 m(-nx, -ny, bound);
    return clip(m, margin * m.norm());
  };
  return clip(Vector3(0.0, 0.0, 1.0), -(f.z_near_m + margin)) && side(1.0, 0.0, f.x_max) &&
         side(-1.0, 0.0, -f.x_min) && side(0.0, 1.0, f.y_max) && side(0.0, -1.0, -f.y_min) &&
         t0 < t1;
}

bool inside(const DrawList::Frustum& f, const Vector3& p) {
  return p.z() >= f.z_near_m && p.x() >= f.x_min * p.z() && p.x() <= f.x_max * p.z() &&
         p.y() >= f.y_min * p.z() && p.y() <= f.y_max * p.z();
}

// Directions at p across an axis: u towards the eye (perpendicular to the axis), s = axis x u.
// False when the eye is (almost) on the axis line.
bool view_frame(const Vector3& p, const Vector3& axis, const Vector3& eye, Vector3& u, Vector3& s,
                double& distance) {
  const Vector3 w = eye - p;
  const Vector3 w_perp = w - w.dot(axis) * axis;
  distance = w_perp.norm();
  if (distance < 1e-9) return false;
  u = w_perp / distance;
  s = axis.cross(u);
  return true;
}

bool ray_hits_cylinder(const Cylinder& c, const Vector3& e, const Vector3& d, double t_max) {
  const Vector3 v = c.b - c.a;
  const double len = v.norm();
  if (len < 1e-12) return false;
  const Vector3 ax = v / len;
  const Vector3 m = e - c.a;
  const double m_ax = m.dot(ax);
  const double d_ax = d.dot(ax);
  const Vector3 m_perp = m - m_ax * ax;
  const Vector3 d_perp = d - d_ax * ax;
  const double r2 = c.radius * c.radius;
  const double A = d_perp.squaredNorm();
  const double B = 2.0 * m_perp.dot(d_perp);
  const double C = m_perp.squaredNorm() - r2;
  const auto axial_ok = [&](double t) {
    const double h = m_ax + t * d_ax;
    return t > 0.0 && t < t_max && h >= 0.0 && h <= len;
  };
  if (C <= 0.0 && m_ax >= 0.0 && m_ax <= len) return true;  // the eye is inside
  if (A > 1e-18) {
    const double disc = B * B - 4.0 * A * C;
    if (disc >= 0.0) {
      const double root = std::sqrt(disc);
      if (axial_ok((-B - root) / (2.0 * A)) || axial_ok((-B + root) / (2.0 * A))) return true;
    }
  }
  // The caps (flat ends).
  if (std::abs(d_ax) > 1e-18) {
    for (const double h : {0.0, len}) {
      const double t = (h - m_ax) / d_ax;
      if (t <= 0.0 || t >= t_max) continue;
      const Vector3 q = m + t * d - h * ax;
      if (q.squaredNorm() <= r2) return true;
    }
  }
  return false;
}

bool ray_hits_box(const Box& b, const Vector3& e, const Vector3& d, double t_max) {
  Vector3 proximal = Vector3::Zero();
  Vector3 distal = Vector3::Zero();
  for (int i = 0; i < 4; ++i) {
    proximal += b.corners[static_cast<std::size_t>(i)];
    distal += b.corners[static_cast<std::size_t>(i + 4)];
  }
  const Vector3 centre = (proximal + distal) / 8.0;
  Vector3 ax0 = distal - proximal;
  if (ax0.norm() < 1e-12) return false;
  ax0.normalize();
  const auto& k = b.corners;
  Vector3 ax1 = (k[1] - k[0]) + (k[2] - k[3]) + (k[5] - k[4]) + (k[6] - k[7]);
  ax1 -= ax1.dot(ax0) * ax0;
  if (ax1.norm() < 1e-12) return false;
  ax1.normalize();
  const Vector3 ax2 = ax0.cross(ax1);
  const std::array<Vector3, 3> axes{ax0, ax1, ax2};
  double t_lo = 0.0;
  double t_hi = t_max;
  for (std::size_t i = 0; i < 3; ++i) {
    double half = 0.0;
    for (const Vector3& corner : k) half = std::max(half, std::abs((corner - centre).dot(axes[i])));
    const double o = (e - centre).dot(axes[i]);
    const double dv = d.dot(axes[i]);
    if (std::abs(dv) < 1e-18) {
      if (std::abs(o) > half) return false;
      continue;
    }
    double ta = (-half - o) / dv;
    double tb = (half - o) / dv;
    if (ta > tb) std::swap(ta, tb);
    t_lo = std::max(t_lo, ta);
    t_hi = std::min(t_hi, tb);
    if (t_lo > t_hi) return false;
  }
  return t_hi > 0.0 && t_lo < t_max;
}

}  // namespace

cv::Scalar shade(const Lighting& lighting, const Material& material, const Vector3& p_E,
                 const Vector3& n_E, const Vector3& p_E_eye, bool lit) {
  const Vector3 to_light = lighting.p_E_light - p_E;
  const double dist = std::max(to_light.norm(), 1e-6);
  const Vector3 l = to_light / dist;
  const Vector3 v = (p_E_eye - p_E).normalized();
  // Surfaces are two-sided: a cap or face seen from behind is lit from the side it is seen.
  const Vector3 n = n_E.dot(v) < 0.0 ? Vector3(-n_E) : n_E;
  const double lambert = lit ? std::max(0.0, n.dot(l)) : 0.0;
  double spec = 0.0;
  if (lambert > 0.0 && (material.specular > 0.0 || material.gloss > 0.0)) {
    const Vector3 h = (l + v).normalized();
    const double nh = std::max(0.0, n.dot(h));
    spec = material.specular * std::pow(nh, material.shininess);
    if (material.gloss > 0.0) spec += material.gloss * std::pow(nh, material.gloss_shininess);
  }
  const double ratio = lighting.reference_distance_m / dist;
  const double k = lighting.scale * std::min(ratio * ratio, lighting.max_falloff);
  const double diffuse = lighting.ambient + (1.0 - lighting.ambient) * lambert;
  cv::Scalar c;
  for (int i = 0; i < 3; ++i) c[i] = std::min(255.0, k * (material.albedo[i] * diffuse + spec));
  return c;
}

bool occluded(const SolidSet& solids, const Vector3& p_E_eye, const Vector3& p_E_target,
              const Owner* ignore) {
  const Vector3 d = p_E_target - p_E_eye;
  constexpr double kTMax = 1.0 - 1e-9;
  for (const Cylinder& c : solids.cylinders) {
    if (ignore != nullptr && c.owner == *ignore) continue;
    if (ray_hits_cylinder(c, p_E_eye, d, kTMax)) return true;
  }
  for (const Box& b : solids.boxes) {
    if (ignore != nullptr && b.owner == *ignore) continue;
    if (ray_hits_box(b, p_E_eye, d, kTMax)) return true;
  }
  return false;
}

void DrawList::begin_piece(double key) {
  Piece p;
  p.key = key;
  p.first_poly = static_cast<std::uint32_t>(polys_.size());
  pieces_.push_back(p);
}

void DrawList::add_poly(const Vector3* points, std::size_t count, const cv::Scalar& colour) {
  Poly poly;
  poly.first = static_cast<std::uint32_t>(points_E_.size());
  poly.count = static_cast<std::uint32_t>(count);
  poly.colour = colour;
  for (std::size_t i = 0; i < count; ++i) {
    points_E_.emplace_back(points[i].x(), points[i].y(), points[i].z());
  }
  polys_.push_back(poly);
  ++pieces_.back().poly_count;
}

void DrawList::add_poly(std::initializer_list<Vector3> points, const cv::Scalar& colour) {
  add_poly(points.begin(), points.size(), colour);
}

void DrawList::add_cylinder(const Cylinder& c, const Lighting& lighting, const Frustum& frustum) {
  const Vector3 v = c.b - c.a;
  const double full = v.norm();
  if (full < 1e-9) return;
  const Vector3 axis = v / full;
  double t0 = 0.0;
  double t1 = 1.0;
  if (!clip_segment(c.a, c.b, frustum, c.radius, t0, t1)) return;
  const Vector3 a = c.a + t0 * v;
  const Vector3 b = c.a + t1 * v;
  const double len = (t1 - t0) * full;
  // Short pieces keep the painter's order right where a shaft passes near the needle.
  const double piece_m = std::max(0.004, 1.5 * c.radius);
  const int sections = std::clamp(static_cast<int>(std::ceil(len / piece_m)), 1, 40);
  for (int k = 0; k < sections; ++k) {
    const Vector3 p0 = a + (len * k / sections) * axis;
    const Vector3 p1 = a + (len * (k + 1) / sections) * axis;
    Vector3 u0, s0, u1, s1;
    double d0 = 0.0;
    double d1 = 0.0;
    if (!view_frame(p0, axis, eye_, u0, s0, d0) || !view_frame(p1, axis, eye_, u1, s1, d1)) {
      continue;
    }
    if (d0 <= c.radius || d1 <= c.radius) continue;  // the eye is inside the cylinder
    // The silhouette lies where the eye's tangent touches the circle, slightly before 90 deg.
    const double phi0 = std::acos(c.radius / d0);
    const double phi1 = std::acos(c.radius / d1);
    const Vector3 mid = 0.5 * (p0 + p1);
    begin_piece((mid - eye_).norm() - c.radius);
    for (const Band& band : kCylinderBands) {
      const double e0 = band.extent * phi0;
      const double e1 = band.extent * phi1;
      const double th = band.shade_at * 0.5 * (phi0 + phi1);
      const Vector3 n = std::cos(th) * (0.5 * (u0 + u1)).normalized() +
                        std::sin(th) * (0.5 * (s0 + s1)).normalized();
      const Vector3 q = mid + c.radius * n;
      // Shadows on the wrist link (the tool band) only: the markers are what the tracker
      // looks at, and shading every piece of the long shaft would cost more than the rest.
      const bool lit = lighting.shadow_casters == nullptr || c.owner != Owner::kWristLink ||
                       !occluded(*lighting.shadow_casters, lighting.p_E_light, q, &c.owner);
      const cv::Scalar colour = shade(lighting, c.material, q, n, eye_, lit);
      // Every band lies in the plane of the silhouette points (offset cos(phi) * r towards the
      // eye), at its lateral extent: the bands then end on the same cross-section as the
      // outline, and a painted band projects centred on its axis point.
      const double r = c.radius;
      const Vector3 q0 = p0 + r * std::cos(phi0) * u0;
      const Vector3 q1 = p1 + r * std::cos(phi1) * u1;
      add_poly({q0 + r * std::sin(e0) * s0, q1 + r * std::sin(e1) * s1, q1 - r * std::sin(e1) * s1,
                q0 - r * std::sin(e0) * s0},
               colour);
    }
    const bool last = k == sections - 1;
    if (last && c.cap_b && t1 >= 1.0 && (eye_ - b).dot(axis) > 0.0) {
      std::array<Vector3, kCapSides> cap;
      for (int i = 0; i < kCapSides; ++i) {
        const double alpha = 2.0 * std::numbers::pi * i / kCapSides;
        cap[static_cast<std::size_t>(i)] =
            b + c.radius * (std::cos(alpha) * u1 + std::sin(alpha) * s1);
      }
      add_poly(cap.data(), cap.size(), shade(lighting, c.material, b, axis, eye_));
    }
  }
}

void DrawList::add_box(const Box& b, const Lighting& lighting, const Frustum& frustum) {
  static constexpr std::array<std::array<int, 4>, 5> kFaces{{
      {4, 5, 6, 7},  // distal end (the proximal one always touches a neighbour or the hinge)
      {0, 4, 7, 3},
      {1, 2, 6, 5},
      {0, 1, 5, 4},
      {3, 7, 6, 2},
  }};
  Vector3 centre = Vector3::Zero();
  for (const Vector3& k : b.corners) centre += k;
  centre /= 8.0;
  double nearest = std::numeric_limits<double>::infinity();
  for (const Vector3& k : b.corners) nearest = std::min(nearest, (k - eye_).norm());
  // Boxes are small (jaw pieces): one wholly inside the widened view is drawn, any other is
  // off-screen or would project through the lens model's far field, so it is dropped.
  for (const Vector3& k : b.corners) {
    if (!inside(frustum, k)) return;
  }
  begin_piece(nearest);
  for (const auto& f : kFaces) {
    const Vector3& q0 = b.corners[static_cast<std::size_t>(f[0])];
    const Vector3& q1 = b.corners[static_cast<std::size_t>(f[1])];
    const Vector3& q2 = b.corners[static_cast<std::size_t>(f[2])];
    const Vector3& q3 = b.corners[static_cast<std::size_t>(f[3])];
    Vector3 n = (q2 - q0).cross(q3 - q1);
    if (n.norm() < 1e-15) continue;
    n.normalize();
    const Vector3 fc = 0.25 * (q0 + q1 + q2 + q3);
    if (n.dot(fc - centre) < 0.0) n = -n;   // outward, whatever the corner order's handedness
    if (n.dot(eye_ - fc) <= 0.0) continue;  // back face
    add_poly({q0, q1, q2, q3}, shade(lighting, b.material, fc, n, eye_));
  }
}

void DrawList::add_tube(const TubeSegment& t, const Lighting& lighting, const Frustum& frustum) {
  Vector3 dir = t.p1 - t.p0;
  const double len = dir.norm();
  if (len < 1e-12 || t.material == nullptr) return;
  dir /= len;
  if (!inside(frustum, t.p0) || !inside(frustum, t.p1)) return;
  Vector3 u0, s0, u1, s1;
  double d0 = 0.0;
  double d1 = 0.0;
  if (!view_frame(t.p0, dir, eye_, u0, s0, d0) || !view_frame(t.p1, dir, eye_, u1, s1, d1)) {
    return;
  }
  const Vector3 mid = 0.5 * (t.p0 + t.p1);
  begin_piece((mid - eye_).norm() - t.radius - t.depth_bias_m);
  const Vector3 um = (u0 + u1).normalized();
  const Vector3 sm = (s0 + s1).normalized();
  for (std::size_t k = 0; k < kTubeBands.size(); ++k) {
    const Band& band = kTubeBands[k];
    // Overlap the neighbours so that anti-aliased ends never let the background show through
    // a joint.
    const Vector3 p0 = t.p0 - (t.extend_start ? kTubeOverlap[k] * len : 0.0) * dir;
    const Vector3 p1 = t.p1 + (t.extend_end ? kTubeOverlap[k] * len : 0.0) * dir;
    const double e = band.extent * 0.5 * std::numbers::pi;
    const double th = band.shade_at * 0.5 * std::numbers::pi;
    const Vector3 n = std::cos(th) * um + std::sin(th) * sm;
    const Vector3 q = mid + t.radius * n;
    const bool lit = lighting.shadow_casters == nullptr ||
                     !occluded(*lighting.shadow_casters, lighting.p_E_light, q, nullptr);
    const cv::Scalar colour = shade(lighting, *t.material, q, n, eye_, lit);
    // As for cylinders, the bands lie in the silhouette plane (for a 0.35 mm wire at tens of
    // millimetres that is the plane of the centreline), so the wire and its painted bands
    // project centred on the centreline.
    const double r = t.radius * std::sin(e);
    add_poly({p0 + r * s0, p1 + r * s1, p1 - r * s1, p0 - r * s0}, colour);
  }
}

void DrawList::build(const SolidSet& solids, const Lighting& lighting, const Frustum& frustum,
                     const Vector3& p_E_eye) {
  eye_ = p_E_eye;
  points_E_.clear();
  polys_.clear();
  pieces_.clear();
  for (const TubeSegment& t : solids.tube) add_tube(t, lighting, frustum);
  for (const Cylinder& c : solids.cylinders) add_cylinder(c, lighting, frustum);
  for (const Box& b : solids.boxes) add_box(b, lighting, frustum);
}

cv::Rect DrawList::project(const StereoRig& rig, Eye eye, cv::Size image_size) {
  order_.resize(pieces_.size());
  for (std::size_t i = 0; i < order_.size(); ++i) order_[i] = static_cast<std::uint32_t>(i);
  std::sort(order_.begin(), order_.end(),
            [this](std::uint32_t a, std::uint32_t b) { return pieces_[a].key > pieces_[b].key; });
  rig.project(eye, points_E_, points_px_);
  double x_min = std::numeric_limits<double>::infinity();
  double y_min = x_min;
  double x_max = -x_min;
  double y_max = -x_min;
  for (cv::Point2d& p : points_px_) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y)) p = cv::Point2d(-kMax_px, -kMax_px);
    p.x = std::clamp(p.x, -kMax_px, kMax_px);
    p.y = std::clamp(p.y, -kMax_px, kMax_px);
    x_min = std::min(x_min, p.x);
    y_min = std::min(y_min, p.y);
    x_max = std::max(x_max, p.x);
    y_max = std::max(y_max, p.y);
  }
  if (points_px_.empty()) return {};
  // Anti-aliasing touches up to a pixel beyond the vertices; two for safety.
  const int x0 = static_cast<int>(std::floor(std::max(x_min, -1e4))) - 2;
  const int y0 = static_cast<int>(std::floor(std::max(y_min, -1e4))) - 2;
  const int x1 = static_cast<int>(std::ceil(std::min(x_max, 1e5))) + 3;
  const int y1 = static_cast<int>(std::ceil(std::min(y_max, 1e5))) + 3;
  return cv::Rect(cv::Point(x0, y0), cv::Point(x1, y1)) &
         cv::Rect(0, 0, image_size.width, image_size.height);
}

void DrawList::draw(cv::Mat& canvas) const {
  for (const std::uint32_t index : order_) {
    const Piece& piece = pieces_[index];
    for (std::uint32_t k = 0; k < piece.poly_count; ++k) {
      const Poly& poly = polys_[piece.first_poly + k];
      scratch_.resize(poly.count);
      for (std::uint32_t i = 0; i < poly.count; ++i) {
        const cv::Point2d& p = points_px_[poly.first + i];
        scratch_[i] = cv::Point(static_cast<int>(std::lround(p.x * kShiftScale)),
                                static_cast<int>(std::lround(p.y * kShiftScale)));
      }
      cv::fillConvexPoly(canvas, scratch_.data(), static_cast<int>(poly.count), poly.colour,
                         cv::LINE_AA, kShift);
    }
  }
}

}  // namespace needlepick::sim_world
