#include "calibration/absolute_orientation.h"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

namespace needlepick {
namespace {

// Smallest spread of the centred points along any direction: ~0 for collinear sets.
double collinearity_measure(const std::vector<PointPair>& pairs, bool use_a) {
  Vector3 centroid = Vector3::Zero();
  for (const PointPair& p : pairs) centroid += use_a ? p.p_A : p.p_B;
  centroid /= static_cast<double>(pairs.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const PointPair& p : pairs) {
    const Vector3 d = (use_a ? p.p_A : p.p_B) - centroid;
    scatter += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  // Eigenvalues ascending; the middle one is ~0 only when the points lie on a line.
  return std::sqrt(std::max(0.0, eig.eigenvalues()[1]) / static_cast<double>(pairs.size()));
}

double triangle_min_height(const Vector3& a, const Vector3& b, const Vector3& c) {
  const double area2 = (b - a).cross(c - a).norm();
  const double longest = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
  return longest > 0.0 ? area2 / longest : 0.0;
}

std::vector<double> residuals(const std::vector<PointPair>& pairs, const Pose& X_AB) {
  std::vector<double> r;
  r.reserve(pairs.size());
  for (const PointPair& p : pairs) r.push_back((p.p_A - X_AB * p.p_B).norm());
  return r;
}

std::vector<int> inliers_of(const std::vector<double>& r, double threshold) {
  std::vector<int> in;
  for (std::size_t i = 0; i < r.size(); ++i) {
    if (r[i] < threshold) in.push_back(static_cast<int>(i));
  }
  return in;
}

std::vector<PointPair> subset(const std::vector<PointPair>& pairs, const std::vector<int>& idx) {
  std::vector<PointPair> out;
  out.reserve(idx.size());
  for (int i : idx) out.push_back(pairs[static_cast<std::size_t>(i)]);
  return out;
}

}  // namespace

Result<Pose> horn_absolute_orientation(const std::vector<PointPair>& pairs) {
  if (pairs.size() < 3) {
    return Status{StatusCode::kInvalidArgument,
                  "registration needs at least 3 point pairs, got " + std::to_string(pairs.size())};
  }
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if (!pairs[i].p_A.allFinite() || !pairs[i].p_B.allFinite()) {
      return Status{StatusCode::kInvalidArgument, "pair " + std::to_string(i) + " is not finite"};
    }
  }
  constexpr double kMinSpread_m = 1e-4;
  if (collinearity_measure(pairs, true) < kMinSpread_m ||
      collinearity_measure(pairs, false) < kMinSpread_m) {
    return Status{StatusCode::kInvalidArgument,
                  "points are collinear (or coincident): the rotation about their line is "
                  "undetermined"};
  }

  Vector3 mean_A = Vector3::Zero();
  Vector3 mean_B = Vector3::Zero();
  for (const PointPair& p : pairs) {
    mean_A += p.p_A;
    mean_B += p.p_B;
  }
  mean_A /= static_cast<double>(pairs.size());
  mean_B /= static_cast<double>(pairs.size());

  // Horn's M = Σ b'_i a'_iᵀ (b in the frame being rotated, a the target), then the symmetric 4x4
  // N whose largest eigenvector is the unit quaternion of the rotation taking B into A.
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  for (const PointPair& p : pairs) M += (p.p_B - mean_B) * (p.p_A - mean_A).transpose();
  const double Sxx = M(0, 0), Sxy = M(0, 1), Sxz = M(0, 2);
  const double Syx = M(1, 0), Syy = M(1, 1), Syz = M(1, 2);
  const double Szx = M(2, 0), Szy = M(2, 1), Szz = M(2, 2);
  Eigen::Matrix4d N;
  N << Sxx + Syy + Szz, Syz - Szy, Szx - Sxz, Sxy - Syx,  //
      Syz - Szy, Sxx - Syy - Szz, Sxy + Syx, Szx + Sxz,   //
      Szx - Sxz, Sxy + Syx, -Sxx + Syy - Szz, Syz + Szy,  //
      Sxy - Syx, Szx + Sxz, Syz + Szy, -Sxx - Syy + Szz;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eig(N);
  const Eigen::Vector4d q = eig.eigenvectors().col(3);  // eigenvalues are ascending
  const Eigen::Quaterniond quat(q[0], q[1], q[2], q[3]);

  Pose X_AB = Pose::Identity();
  X_AB.linear() = quat.normalized().toRotationMatrix();
  X_AB.translation() = mean_A - X_AB.linear() * mean_B;
  return X_AB;
}

Result<RegistrationResult> register_points(const std::vector<PointPair>& pairs,
                                           const RobustRegistrationOptions& options) {
  // Validate the whole set first so that degenerate input gets the clear error.
  if (Result<Pose> all = horn_absolute_orientation(pairs); !all) return all.status();
  const int n = static_cast<int>(pairs.size());

  std::vector<std::array<int, 3>> triples;
  const long long total = static_cast<long long>(n) * (n - 1) * (n - 2) / 6;
  if (total <= options.max_triples) {
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < n; ++j) {
        for (int k = j + 1; k < n; ++k) triples.push_back({i, j, k});
      }
    }
  } else {
    std::mt19937_64 rng(options.seed);
    std::uniform_int_distribution<int> pick(0, n - 1);
    while (static_cast<int>(triples.size()) < options.max_triples) {
      const int i = pick(rng), j = pick(rng), k = pick(rng);
      if (i != j && j != k && i != k) triples.push_back({i, j, k});
    }
  }

  std::vector<int> best;
  double best_rms = 0.0;
  for (const auto& t : triples) {
    const PointPair& a = pairs[static_cast<std::size_t>(t[0])];
    const PointPair& b = pairs[static_cast<std::size_t>(t[1])];
    const PointPair& c = pairs[static_cast<std::size_t>(t[2])];
    if (triangle_min_height(a.p_A, b.p_A, c.p_A) < options.min_triangle_height_m ||
        triangle_min_height(a.p_B, b.p_B, c.p_B) < options.min_triangle_height_m) {
      continue;
    }
    const Result<Pose> X = horn_absolute_orientation({a, b, c});
    if (!X) continue;
    const std::vector<double> r = residuals(pairs, *X);
    const std::vector<int> in = inliers_of(r, options.inlier_threshold_m);
    double sq = 0.0;
    for (int i : in) sq += r[static_cast<std::size_t>(i)] * r[static_cast<std::size_t>(i)];
    const double rms = in.empty() ? 0.0 : std::sqrt(sq / static_cast<double>(in.size()));
    if (in.size() > best.size() || (in.size() == best.size() && rms < best_rms)) {
      best = in;
      best_rms = rms;
    }
  }
  if (best.size() < 3) {
    std::ostringstream s;
    s << "no three pairs agree within " << options.inlier_threshold_m * 1000.0
      << " mm: the pairs do not describe one rigid transform";
    return Status{StatusCode::kInvalidArgument, s.str()};
  }

  // Refit on the consensus set until it is stable (a few rounds at most).
  RegistrationResult out;
  std::vector<int> in = best;
  for (int round = 0; round < 10; ++round) {
    const Result<Pose> X = horn_absolute_orientation(subset(pairs, in));
    if (!X) return X.status();
    out.X_AB = *X;
    out.residuals_m = residuals(pairs, out.X_AB);
    std::vector<int> next = inliers_of(out.residuals_m, options.inlier_threshold_m);
    if (next == in || next.size() < 3) break;
    in = next;
  }
  out.inliers = in;
  double sq = 0.0;
  for (int i : in) {
    const double r = out.residuals_m[static_cast<std::size_t>(i)];
    sq += r * r;
    out.max_m = std::max(out.max_m, r);
  }
  out.rms_m = std::sqrt(sq / static_cast<double>(in.size()));
  for (int i = 0; i < n; ++i) {
    if (std::find(in.begin(), in.end(), i) == in.end()) out.outliers.push_back(i);
  }
  return out;
}

}  // namespace needlepick
