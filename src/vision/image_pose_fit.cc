#include "vision/image_pose_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace needlepick {
namespace {

using Matrix6 = Eigen::Matrix<double, 6, 6>;
using Vector6 = Eigen::Matrix<double, 6, 1>;
/// At most 3 markers × 2 eyes × 3 residuals (across, along, direction).
constexpr int kMaxResiduals = static_cast<int>(kMarkerCount) * 2 * 3;
using Residuals = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxResiduals, 1>;
using Jacobian = Eigen::Matrix<double, Eigen::Dynamic, 6, 0, kMaxResiduals, 6>;

Rotation rotation_exp(const Vector3& w) {
  const double angle = w.norm();
  if (angle < 1e-15) return Rotation::Identity();
  return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
}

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
}

ImagePoseFit::ImagePoseFit(const StereoRig& rig, const NeedleModel& model,
                           const ImagePoseFitConfig& config)
    : rig_(rig), model_(model), config_(config), X_FE_(rig.X_FE()) {
  validate(config);
}

ImagePoseFitResult ImagePoseFit::fit(const StereoObservation& observation, const Pose& X_prior,
                                     const Matrix6& prior_covariance) const {
  ImagePoseFitResult result;
  if (!X_prior.matrix().allFinite() || !prior_covariance.allFinite()) return result;
  const Eigen::LDLT<Matrix6> prior_ldlt(prior_covariance);
  if (prior_ldlt.info() != Eigen::Success || !(prior_ldlt.vectorD().array() > 0.0).all()) {
    return result;
  }
  const Matrix6 information_prior = prior_ldlt.solve(Matrix6::Identity());

  // Pinhole projection in undistorted pixels (the observations are undistorted once).
  auto project = [&](bool right, const Vector3& p_E, Eigen::Vector2d& px) {
    const Vector3 p = right ? Vector3(X_FE_ * p_E) : p_E;
    if (!(p.z() > 1e-6)) return false;
    const cv::Matx33d& K = rig_.K(right ? Eye::kRight : Eye::kLeft);
    px.x() = K(0, 0) * p.x() / p.z() + K(0, 1) * p.y() / p.z() + K(0, 2);
    px.y() = K(1, 1) * p.y() / p.z() + K(1, 2);
    return true;
  };

  const double half_band =
      0.5 * model_.config().marker_band_length_m / model_.config().arc_length_m;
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
      t.m_N = model_.marker_N(kAllMarkers[m]);
      const double s0 = model_.config().marker_arc_fractions[m];
      t.band_a_N = model_.point_N(s0 - half_band);
      t.band_b_N = model_.point_N(s0 + half_band);
      in[0] = o.p_px;
      rig_.undistort(right ? Eye::kRight : Eye::kLeft, in, out);
      if (out.empty() || !std::isfinite(out[0].x) || !std::isfinite(out[0].y)) continue;
      t.z_px = {out[0].x, out[0].y};
      // The band as the prior pose projects it: its length and direction.
      Eigen::Vector2d a_px, b_px;
      if (!project(right, X_prior * t.band_a_N, a_px) ||
          !project(right, X_prior * t.band_b_N, b_px)) {
        continue;
      }
      const double expected_length = (b_px - a_px).norm();
      const Eigen::Vector2d predicted_axis = expected_length > 1e-9
                                                 ? Eigen::Vector2d((b_px - a_px) / expected_length)
                                                 : Eigen::Vector2d::UnitX();
      const Eigen::Vector2d observed_axis(o.axis.x, o.axis.y);
      // A stub's shape follows the occluder's edge as much as the band: only (nearly) whole
      // bands give a direction.
      t.has_direction = o.length_px >= config_.min_axis_length_px &&
                        o.length_px >= 0.8 * expected_length &&
                        std::abs(observed_axis.norm() - 1.0) < 1e-3;
      t.axis = t.has_direction ? observed_axis : predicted_axis;
      // A band shorter than expected is partly hidden: its centroid may be off along it by up
      // to half the missing length, and (cut obliquely, or only a sliver left) a little across.
      const double missing_px = std::max(0.0, expected_length - o.length_px);
      t.sigma_across_px = config_.centroid_std_px + 0.1 * missing_px;
      t.sigma_along_px = config_.centroid_std_px + 0.5 * missing_px;
      t.sigma_direction_rad =
          std::max(config_.axis_std_floor_rad, 0.6 / std::max(o.length_px, 1e-3));
      terms.push_back(t);
    }
  }
  if (terms.empty()) return result;

  std::vector<bool> active(terms.size(), true);
  auto residuals = [&](const Vector6& xi, Residuals& r) {
    const Pose X = perturbed(X_prior, xi);
    r.resize(0);
    int n = 0;
    Residuals tmp(kMaxResiduals);
    for (std::size_t k = 0; k < terms.size(); ++k) {
      if (!active[k]) continue;
      const EyeTerm& t = terms[k];
      Eigen::Vector2d c_px, a_px, b_px;
      const bool ok = project(t.right, X * t.m_N, c_px) && project(t.right, X * t.band_a_N, a_px) &&
                      project(t.right, X * t.band_b_N, b_px);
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
    r = tmp.head(n);
  };

  auto solve = [&](Vector6& xi, Matrix6& H) {
    xi.setZero();
    Residuals r, r_step;
    Jacobian J;
    for (int it = 0; it < config_.iterations; ++it) {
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
  };

  Vector6 xi;
  Matrix6 H;
  if (!solve(xi, H)) return result;
  // One round of outlier rejection on the across-band residual (the one truncation cannot
  // explain).
  bool dropped = false;
  {
    const Pose X = perturbed(X_prior, xi);
    for (std::size_t k = 0; k < terms.size(); ++k) {
      const EyeTerm& t = terms[k];
      Eigen::Vector2d c_px;
      if (!project(t.right, X * t.m_N, c_px)) continue;
      const Eigen::Vector2d across(-t.axis.y(), t.axis.x());
      if (std::abs((t.z_px - c_px).dot(across)) > config_.outlier_sigma * t.sigma_across_px) {
        active[k] = false;
        dropped = true;
      }
    }
  }
  const std::size_t remaining =
      static_cast<std::size_t>(std::count(active.begin(), active.end(), true));
  if (remaining == 0) return result;
  if (dropped && !solve(xi, H)) return result;

  const Pose X = perturbed(X_prior, xi);
  double sum_sq = 0.0;
  for (std::size_t k = 0; k < terms.size(); ++k) {
    if (!active[k]) continue;
    const EyeTerm& t = terms[k];
    Eigen::Vector2d c_px;
    if (!project(t.right, X * t.m_N, c_px)) return result;
    const Eigen::Vector2d across(-t.axis.y(), t.axis.x());
    sum_sq += std::pow((t.z_px - c_px).dot(across), 2);
    result.used[t.marker][t.right ? 1 : 0] = true;
  }
  result.observations = remaining;
  result.rms_across_px = std::sqrt(sum_sq / static_cast<double>(remaining));
  result.X_EN = X;
  result.X_EN.linear() =
      Eigen::Quaterniond(X.linear()).normalized().toRotationMatrix();  // stays a rotation
  result.covariance = H.ldlt().solve(Matrix6::Identity());
  result.ok = result.X_EN.matrix().allFinite() && result.covariance.allFinite();
  return result;
}

}  // namespace needlepick
