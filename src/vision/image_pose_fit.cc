#include "vision/image_pose_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace needlepick {
namespace {

using Matrix6 = Eigen::Matrix<double, 6, 6>;
using Vector6 = Eigen::Matrix<double, 6, 1>;
/// At most 3 markers × 2 eyes × 3 residuals (across, along, direction), plus the wire points.
constexpr int kMaxWireSamples = 64;
constexpr int kMaxResiduals = static_cast<int>(kMarkerCount) * 2 * 3 + 2 * kMaxWireSamples;
using Residuals = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxResiduals, 1>;
using Jacobian = Eigen::Matrix<double, Eigen::Dynamic, 6, 0, kMaxResiduals, 6>;

Pose perturbed(const Pose& X, const Vector6& xi) {
  Pose out = Pose::Identity();
  out.linear() = X.linear() * rotation_exp(xi.tail<3>());
  out.translation() = X.translation() + X.linear() * xi.head<3>();
  return out;
}

/// One marker in one eye, ready for the residuals.
struct EyeTerm {
  std::size_t marker = 0;
  bool right = false;
  Vector3 m_N = Vector3::Zero();
  Vector3 band_a_N = Vector3::Zero();  // band ends in N
  Vector3 band_b_N = Vector3::Zero();
  Eigen::Vector2d z_px = Eigen::Vector2d::Zero();   // undistorted centroid
  Eigen::Vector2d axis = Eigen::Vector2d::UnitX();  // unit, along the band
  bool has_direction = false;
  double sigma_across_px = 0.5;
  double sigma_along_px = 0.5;
  double sigma_direction_rad = 0.1;
};

/// A point of the bare wire found in one eye.
struct WireTerm {
  bool right = false;
  Vector3 p_N = Vector3::Zero();
  Eigen::Vector2d m_px = Eigen::Vector2d::Zero();     // undistorted
  Eigen::Vector2d normal = Eigen::Vector2d::UnitY();  // unit, across the arc (undistorted)
};

/// Bilinear "whiteness" min(B, G, R) of an 8-bit BGR image; -1 outside. The wire is bright and
/// colourless: against pink tissue its smallest channel stands out far more than its grey
/// level does (tissue is bright in red), and against grey surfaces the two are the same.
double whiteness_at(const cv::Mat& bgr, double x, double y) {
  const int x0 = static_cast<int>(std::floor(x));
  const int y0 = static_cast<int>(std::floor(y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= bgr.cols || y0 + 1 >= bgr.rows) return -1.0;
  const double fx = x - x0, fy = y - y0;
  auto g = [&](int xx, int yy) {
    const cv::Vec3b& p = bgr.at<cv::Vec3b>(yy, xx);
    return static_cast<double>(std::min({p[0], p[1], p[2]}));
  };
  return (1 - fy) * ((1 - fx) * g(x0, y0) + fx * g(x0 + 1, y0)) +
         fy * ((1 - fx) * g(x0, y0 + 1) + fx * g(x0 + 1, y0 + 1));
}

}  // namespace

void validate(const ImagePoseFitConfig& c) {
  auto require = [](bool ok, const char* field, const char* problem) {
    if (!ok) throw std::invalid_argument(std::string("image pose fit: ") + field + ": " + problem);
  };
  require(c.centroid_std_px > 0.0, "centroid_std_px", "must be > 0");
  require(c.axis_std_floor_rad > 0.0, "axis_std_floor_rad", "must be > 0");
  require(c.min_axis_length_px >= 0.0, "min_axis_length_px", "must be >= 0");
  require(c.outlier_sigma > 0.0, "outlier_sigma", "must be > 0");
  require(c.iterations >= 1 && c.iterations <= 50, "iterations", "must be in [1, 50]");
  require(c.wire_samples >= 0 && c.wire_samples <= kMaxWireSamples, "wire_samples",
          "must be in [0, 64]");
  require(c.wire_band_clearance >= 0.0 && c.wire_band_clearance < 0.5, "wire_band_clearance",
          "must be in [0, 0.5)");
  require(c.wire_search_px >= 1.0 && c.wire_search_px <= 100.0, "wire_search_px",
          "must be in [1, 100]");
  require(c.wire_min_contrast > 0.0, "wire_min_contrast", "must be > 0");
  require(c.wire_std_px > 0.0, "wire_std_px", "must be > 0");
}

ImagePoseFit::ImagePoseFit(const StereoRig& rig, const NeedleModel& model,
                           const ImagePoseFitConfig& config)
    : rig_(rig), model_(model), config_(config), X_FE_(rig.X_FE()) {
  validate(config);
}

namespace {

/// What the fit's steps share: the rig, the model, the configuration and the prior.
struct FitContext {
  const StereoRig& rig;
  const NeedleModel& model;
  const ImagePoseFitConfig& config;
  const Pose& X_FE;
  const Pose& X_prior;
  /// Half a band's length as a fraction of the arc.
  double half_band = 0.0;

  /// Pinhole projection in undistorted pixels (the observations are undistorted once).
  bool project(bool right, const Vector3& p_E, Eigen::Vector2d& px) const {
    const Vector3 p = right ? Vector3(X_FE * p_E) : p_E;
    if (!(p.z() > 1e-6)) return false;
    const cv::Matx33d& K = rig.K(right ? Eye::kRight : Eye::kLeft);
    px.x() = K(0, 0) * p.x() / p.z() + K(0, 1) * p.y() / p.z() + K(0, 2);
    px.y() = K(1, 1) * p.y() / p.z() + K(1, 2);
    return true;
  }
};

/// Each marker seen in each eye, with its uncertainties from how whole the band looks.
std::vector<EyeTerm> band_terms(const FitContext& ctx, const StereoObservation& observation) {
  std::vector<EyeTerm> terms;
  terms.reserve(2 * kMarkerCount);
  std::vector<cv::Point2d> in(1), out;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    for (int e = 0; e < 2; ++e) {
      const bool right = e == 1;
      const MarkerObservation& o =
          right ? observation.markers[m].right : observation.markers[m].left;
      if (!o.found || !std::isfinite(o.p_px.x) || !std::isfinite(o.p_px.y)) continue;
      EyeTerm t;
      t.marker = m;
      t.right = right;
      t.m_N = ctx.model.marker_N(kAllMarkers[m]);
      const double s0 = ctx.model.config().marker_arc_fractions[m];
      t.band_a_N = ctx.model.point_N(s0 - ctx.half_band);
      t.band_b_N = ctx.model.point_N(s0 + ctx.half_band);
      in[0] = o.p_px;
      ctx.rig.undistort(right ? Eye::kRight : Eye::kLeft, in, out);
      if (out.empty() || !std::isfinite(out[0].x) || !std::isfinite(out[0].y)) continue;
      t.z_px = {out[0].x, out[0].y};
      // The band as the prior pose projects it: its length and direction.
      Eigen::Vector2d a_px, b_px;
      if (!ctx.project(right, ctx.X_prior * t.band_a_N, a_px) ||
          !ctx.project(right, ctx.X_prior * t.band_b_N, b_px)) {
        continue;
      }
      const double expected_length = (b_px - a_px).norm();
      const Eigen::Vector2d predicted_axis = expected_length > 1e-9
                                                 ? Eigen::Vector2d((b_px - a_px) / expected_length)
                                                 : Eigen::Vector2d::UnitX();
      const Eigen::Vector2d observed_axis(o.axis.x, o.axis.y);
      // A stub's shape follows the occluder's edge as much as the band: only (nearly) whole
      // bands give a direction.
      t.has_direction = o.length_px >= ctx.config.min_axis_length_px &&
                        o.length_px >= 0.8 * expected_length &&
                        std::abs(observed_axis.norm() - 1.0) < 1e-3;
      t.axis = t.has_direction ? observed_axis : predicted_axis;
      // A band shorter than expected is partly hidden: its centroid may be off along it by up
      // to half the missing length, and (cut obliquely, or only a sliver left) a little across.
      const double missing_px = std::max(0.0, expected_length - o.length_px);
      t.sigma_across_px = ctx.config.centroid_std_px + 0.1 * missing_px;
      t.sigma_along_px = ctx.config.centroid_std_px + 0.5 * missing_px;
      t.sigma_direction_rad =
          std::max(ctx.config.axis_std_floor_rad, 0.6 / std::max(o.length_px, 1e-3));
      terms.push_back(t);
    }
  }
  return terms;
}

/// The bright bar's sub-pixel offset along `n` from `c` (distorted pixels), if one is clear.
std::optional<double> wire_offset_px(const cv::Mat& image, const cv::Point2d& c,
                                     const cv::Point2d& n, double side_px,
                                     const ImagePoseFitConfig& config) {
  const int range = static_cast<int>(std::ceil(config.wire_search_px));
  double best = -1.0;
  int best_o = 0;
  std::vector<double> response(static_cast<std::size_t>(2 * range + 1), -1.0);
  for (int o = -range; o <= range; ++o) {
    const cv::Point2d at = c + o * n;
    const double centre = whiteness_at(image, at.x, at.y);
    const double before = whiteness_at(image, at.x - side_px * n.x, at.y - side_px * n.y);
    const double after = whiteness_at(image, at.x + side_px * n.x, at.y + side_px * n.y);
    if (centre < 0.0 || before < 0.0 || after < 0.0) continue;
    // A bright bar: brighter than both sides (a step edge is brighter than one side only).
    const double contrast = std::min(centre - before, centre - after);
    response[static_cast<std::size_t>(o + range)] = contrast;
    if (contrast > best) {
      best = contrast;
      best_o = o;
    }
  }
  if (best < config.wire_min_contrast || std::abs(best_o) == range) return std::nullopt;
  // Sub-pixel peak of the response (parabola through the neighbours).
  const double r0 = response[static_cast<std::size_t>(best_o - 1 + range)];
  const double r2 = response[static_cast<std::size_t>(best_o + 1 + range)];
  double offset = best_o;
  const double denom = r0 - 2.0 * best + r2;
  if (r0 >= 0.0 && r2 >= 0.0 && denom < 0.0) offset += 0.5 * (r0 - r2) / denom;
  return offset;
}

/// The bare wire in one eye's image, searched once across where the prior puts it.
void find_wire(const FitContext& ctx, int e, const cv::Mat& image, std::vector<WireTerm>& wire) {
  const Eye eye = e == 0 ? Eye::kLeft : Eye::kRight;
  std::vector<cv::Point3d> points;
  std::vector<double> fractions;
  for (int k = 0; k < ctx.config.wire_samples; ++k) {
    const double s = (k + 0.5) / ctx.config.wire_samples;
    bool near_band = false;
    for (double s_band : ctx.model.config().marker_arc_fractions) {
      near_band =
          near_band || std::abs(s - s_band) < ctx.half_band + ctx.config.wire_band_clearance;
    }
    if (near_band) continue;
    const Vector3 p = needle_point(ctx.X_prior, ctx.model, s);
    const Vector3 q = p + 1e-4 * needle_tangent(ctx.X_prior, ctx.model, s);
    points.emplace_back(p.x(), p.y(), p.z());
    points.emplace_back(q.x(), q.y(), q.z());
    fractions.push_back(s);
  }
  if (fractions.empty()) return;
  std::vector<cv::Point2d> px;
  ctx.rig.project(eye, points, px);
  const double depth = std::max(ctx.rig.depth_m(eye, ctx.X_prior.translation()), 1e-3);
  const double half_width_px =
      std::max(1.5, 0.5 * ctx.model.config().wire_diameter_m * ctx.rig.K(eye)(0, 0) / depth);
  const double side_px = half_width_px + 1.5;  // just off the bar on either side
  std::vector<cv::Point2d> found, found_plus_normal;
  std::vector<std::size_t> found_index;
  for (std::size_t k = 0; k < fractions.size(); ++k) {
    const cv::Point2d c = px[2 * k];
    cv::Point2d t = px[2 * k + 1] - c;
    const double tn = cv::norm(t);
    if (!(tn > 1e-9)) continue;
    t /= tn;
    const cv::Point2d n(-t.y, t.x);
    const std::optional<double> offset = wire_offset_px(image, c, n, side_px, ctx.config);
    if (!offset) continue;
    found.push_back(c + *offset * n);
    found_plus_normal.push_back(c + *offset * n + n);
    found_index.push_back(k);
  }
  std::vector<cv::Point2d> found_u, plus_u;
  ctx.rig.undistort(eye, found, found_u);
  ctx.rig.undistort(eye, found_plus_normal, plus_u);
  for (std::size_t i = 0; i < found_u.size(); ++i) {
    WireTerm w;
    w.right = e == 1;
    w.p_N = ctx.model.point_N(fractions[found_index[i]]);
    w.m_px = {found_u[i].x, found_u[i].y};
    Eigen::Vector2d n(plus_u[i].x - found_u[i].x, plus_u[i].y - found_u[i].y);
    if (!(n.norm() > 1e-9) || !w.m_px.allFinite()) continue;
    w.normal = n.normalized();
    wire.push_back(w);
  }
}

/// The least-squares problem: whitened residuals of the active terms at X_prior ⊞ xi, and its
/// Gauss–Newton solution with the prior.
struct FitProblem {
  const FitContext& ctx;
  const Matrix6& information_prior;
  const std::vector<EyeTerm>& terms;
  const std::vector<WireTerm>& wire;
  std::vector<bool> active;
  std::vector<bool> wire_active;

  void residuals(const Vector6& xi, Residuals& r) const {
    const Pose X = perturbed(ctx.X_prior, xi);
    r.resize(0);
    int n = 0;
    Residuals tmp(kMaxResiduals);
    for (std::size_t k = 0; k < terms.size(); ++k) {
      if (!active[k]) continue;
      const EyeTerm& t = terms[k];
      Eigen::Vector2d c_px = Eigen::Vector2d::Zero(), a_px = Eigen::Vector2d::Zero(),
                      b_px = Eigen::Vector2d::Zero();
      const bool ok = ctx.project(t.right, X * t.m_N, c_px) &&
                      ctx.project(t.right, X * t.band_a_N, a_px) &&
                      ctx.project(t.right, X * t.band_b_N, b_px);
      const Eigen::Vector2d d = ok ? Eigen::Vector2d(t.z_px - c_px) : Eigen::Vector2d(1e3, 1e3);
      const Eigen::Vector2d across(-t.axis.y(), t.axis.x());
      tmp(n++) = d.dot(across) / t.sigma_across_px;
      tmp(n++) = d.dot(t.axis) / t.sigma_along_px;
      if (t.has_direction) {
        Eigen::Vector2d dir = b_px - a_px;
        const double len = dir.norm();
        dir = len > 1e-9 ? Eigen::Vector2d(dir / len) : t.axis;
        if (dir.dot(t.axis) < 0.0) dir = -dir;  // a band's axis has no sign
        tmp(n++) = (t.axis.x() * dir.y() - t.axis.y() * dir.x()) / t.sigma_direction_rad;
      }
    }
    for (std::size_t k = 0; k < wire.size(); ++k) {
      if (!wire_active[k]) continue;
      const WireTerm& w = wire[k];
      Eigen::Vector2d c_px;
      const bool ok = ctx.project(w.right, X * w.p_N, c_px);
      tmp(n++) = ok ? w.normal.dot(c_px - w.m_px) / ctx.config.wire_std_px : 1e3;
    }
    r = tmp.head(n);
  }

  bool solve(Vector6& xi, Matrix6& H) const {
    xi.setZero();
    Residuals r, r_step;
    Jacobian J;
    for (int it = 0; it < ctx.config.iterations; ++it) {
      residuals(xi, r);
      // Huber weights (IRLS, threshold 2σ): one wrong observation pulls linearly, not
      // quadratically, so the rejection below can still see it.
      Residuals w =
          r.cwiseAbs().unaryExpr([](double a) { return a <= 2.0 ? 1.0 : std::sqrt(2.0 / a); });
      J.resize(r.size(), 6);
      for (int j = 0; j < 6; ++j) {
        // Steps of 1 µm and 10 µrad: far above rounding, far below any curvature that matters.
        const double h = j < 3 ? 1e-6 : 1e-5;
        Vector6 xi_h = xi;
        xi_h(j) += h;
        residuals(xi_h, r_step);
        J.col(j) = (r_step - r) / h;
      }
      J = w.asDiagonal() * J;
      r = w.cwiseProduct(r);
      H = J.transpose() * J + information_prior;
      const Vector6 g = J.transpose() * r + information_prior * xi;
      const Vector6 delta = -H.ldlt().solve(g);
      if (!delta.allFinite()) return false;
      xi += delta;
      if (delta.head<3>().norm() < 1e-8 && delta.tail<3>().norm() < 1e-7) break;
    }
    residuals(xi, r);
    return xi.allFinite() && r.allFinite();
  }

  /// One round of outlier rejection at X_prior ⊞ xi on the across-band residual (the one
  /// truncation cannot explain) and the wire's; returns whether any term was dropped.
  bool reject_outliers(const Vector6& xi) {
    bool dropped = false;
    const Pose X = perturbed(ctx.X_prior, xi);
    for (std::size_t k = 0; k < terms.size(); ++k) {
      const EyeTerm& t = terms[k];
      Eigen::Vector2d c_px;
      if (!ctx.project(t.right, X * t.m_N, c_px)) continue;
      const Eigen::Vector2d across(-t.axis.y(), t.axis.x());
      if (std::abs((t.z_px - c_px).dot(across)) > ctx.config.outlier_sigma * t.sigma_across_px) {
        active[k] = false;
        dropped = true;
      }
    }
    for (std::size_t k = 0; k < wire.size(); ++k) {
      const WireTerm& w = wire[k];
      Eigen::Vector2d c_px;
      if (!ctx.project(w.right, X * w.p_N, c_px) ||
          std::abs(w.normal.dot(c_px - w.m_px)) >
              ctx.config.outlier_sigma * ctx.config.wire_std_px) {
        wire_active[k] = false;
        dropped = true;
      }
    }
    return dropped;
  }
};

}  // namespace

ImagePoseFitResult ImagePoseFit::fit(const StereoObservation& observation, const Pose& X_prior,
                                     const Matrix6& prior_covariance, const cv::Mat* left_bgr,
                                     const cv::Mat* right_bgr) const {
  ImagePoseFitResult result;
  if (!X_prior.matrix().allFinite() || !prior_covariance.allFinite()) return result;
  const Eigen::LDLT<Matrix6> prior_ldlt(prior_covariance);
  if (prior_ldlt.info() != Eigen::Success || !(prior_ldlt.vectorD().array() > 0.0).all()) {
    return result;
  }
  const Matrix6 information_prior = prior_ldlt.solve(Matrix6::Identity());
  const FitContext ctx{
      rig_,  model_,  config_,
      X_FE_, X_prior, 0.5 * model_.config().marker_band_length_m / model_.config().arc_length_m};
  const std::vector<EyeTerm> terms = band_terms(ctx, observation);
  if (terms.empty()) return result;
  std::vector<WireTerm> wire;
  for (int e = 0; e < 2 && config_.wire_samples > 0; ++e) {
    const cv::Mat* image = e == 0 ? left_bgr : right_bgr;
    if (image == nullptr || image->type() != CV_8UC3 || image->size() != rig_.image_size()) {
      continue;
    }
    find_wire(ctx, e, *image, wire);
  }

  FitProblem problem{ctx,
                     information_prior,
                     terms,
                     wire,
                     std::vector<bool>(terms.size(), true),
                     std::vector<bool>(wire.size(), true)};
  Vector6 xi;
  Matrix6 H;
  if (!problem.solve(xi, H)) return result;
  const bool dropped = problem.reject_outliers(xi);
  const std::size_t remaining =
      static_cast<std::size_t>(std::count(problem.active.begin(), problem.active.end(), true));
  if (remaining == 0) return result;
  if (dropped && !problem.solve(xi, H)) return result;

  const Pose X = perturbed(X_prior, xi);
  double sum_sq = 0.0;
  for (std::size_t k = 0; k < terms.size(); ++k) {
    if (!problem.active[k]) continue;
    const EyeTerm& t = terms[k];
    Eigen::Vector2d c_px;
    if (!ctx.project(t.right, X * t.m_N, c_px)) return result;
    const Eigen::Vector2d across(-t.axis.y(), t.axis.x());
    sum_sq += std::pow((t.z_px - c_px).dot(across), 2);
    result.used[t.marker][t.right ? 1 : 0] = true;
  }
  result.observations = remaining;
  result.wire_points = static_cast<std::size_t>(
      std::count(problem.wire_active.begin(), problem.wire_active.end(), true));
  result.rms_across_px = std::sqrt(sum_sq / static_cast<double>(remaining));
  result.X_EN = X;
  result.X_EN.linear() =
      Eigen::Quaterniond(X.linear()).normalized().toRotationMatrix();  // stays a rotation
  result.covariance = H.ldlt().solve(Matrix6::Identity());
  result.ok = result.X_EN.matrix().allFinite() && result.covariance.allFinite();
  return result;
}

}  // namespace needlepick
