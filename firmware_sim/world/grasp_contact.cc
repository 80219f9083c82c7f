// The finger-wire contact of the grasp model: penetration of the wire into the fingers and the
// push that resolves it, the anchor's loads, the closing stroke and the seating of the wire.
#include "firmware_sim/world/grasp_contact.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace needlepick::sim_world {
namespace {

using grasp_contact::anchor_load;
using grasp_contact::AnchorLoad;
using grasp_contact::kTouch_m;

// Arc sampling step of the finger-wire collision (below the wire radius, so a finger cannot
// slip between two samples unnoticed) and its iteration budget.
constexpr double kCollisionStep_m = 1e-4;
constexpr int kPushIterations = 24;
// Steps of the closing stroke in the one-finger phase of the contact.
constexpr int kClosingSteps = 2000;
constexpr int kSeatIterations = 12;

// The deepest penetration of a wire disc (centre p_T, radius r) into finger `sign` (+1 the
// finger on +y_T) open by the half-angle `half`, and the direction that pushes it out (in T).
struct Penetration {
  double depth_m = 0.0;
  Vector3 normal_T = Vector3::Zero();
};

Penetration finger_contact(const Vector3& p_T, const JawConfig& jaw, double half, double sign,
                           double r) {
  const Vector3 hinge(0.0, 0.0, -jaw.length_m);
  const Vector3 t(0.0, sign * std::sin(half), std::cos(half));   // along the finger
  const Vector3 n(0.0, -sign * std::cos(half), std::sin(half));  // out of its face, into the gap
  const Vector3 d = p_T - hinge;
  const double x = d.x();
  const double u = d.dot(t);
  const double v = -d.dot(n);  // depth behind the gripping face
  const double hw = 0.5 * jaw.width_m;
  const double dx = std::max(std::abs(x) - hw, 0.0);
  const double du = std::max({-u, u - jaw.length_m, 0.0});
  const double dv = std::max({-v, v - jaw.finger_thickness_m, 0.0});
  Penetration out;
  const double outside = std::sqrt(dx * dx + du * du + dv * dv);
  if (outside > 0.0) {
    if (outside >= r) return out;
    const Vector3 closest = hinge + std::clamp(x, -hw, hw) * Vector3::UnitX() +
                            std::clamp(u, 0.0, jaw.length_m) * t -
                            std::clamp(v, 0.0, jaw.finger_thickness_m) * n;
    out.depth_m = r - outside;
    out.normal_T = (p_T - closest) / outside;
    return out;
  }
  // Centre inside the finger: out through the nearest face.
  const double faces[5] = {hw - std::abs(x), u, jaw.length_m - u, v, jaw.finger_thickness_m - v};
  const Vector3 normals[5] = {(x >= 0.0 ? 1.0 : -1.0) * Vector3::UnitX(), -t, t, n, -n};
  std::size_t k = 0;
  for (std::size_t i = 1; i < 5; ++i) {
    if (faces[i] < faces[k]) k = i;
  }
  out.depth_m = r + faces[k];
  out.normal_T = normals[k];
  return out;
}

struct Deepest {
  Penetration contact;
  Vector3 p_T = Vector3::Zero();
};

// Deepest penetration of the needle at X_TN into either finger. Allocation-free.
Deepest deepest_penetration(const Needle& needle, const JawConfig& jaw, double jaw_angle_rad,
                            const Pose& X_TN) {
  Deepest best;
  const double half = 0.5 * std::clamp(jaw_angle_rad, 0.0, 3.0);
  const double r = needle.wire_radius();
  // Quick rejection: the needle's circle against a ball about the hinge holding both fingers.
  const Vector3 hinge(0.0, 0.0, -jaw.length_m);
  const double reach =
      std::sqrt(jaw.length_m * jaw.length_m + jaw.finger_thickness_m * jaw.finger_thickness_m +
                0.25 * jaw.width_m * jaw.width_m);
  if ((X_TN.translation() - hinge).norm() > needle.radius() + r + reach) return best;
  const int n = static_cast<int>(std::ceil(needle.arc_length() / kCollisionStep_m)) + 1;
  for (int i = 0; i < n; ++i) {
    const Vector3 p = X_TN * needle.point(needle.arc_length() * i / (n - 1));
    for (const double sign : {1.0, -1.0}) {
      const Penetration c = finger_contact(p, jaw, half, sign, r);
      if (c.depth_m > best.contact.depth_m) {
        best.contact = c;
        best.p_T = p;
      }
    }
  }
  return best;
}

// A rigid motion of the needle in T: rotation `w_T` (rotation vector) about the point `a_T`, then
// the translation `v_T`. Applied on the left of X_TN.
Pose motion_about(const Vector3& a_T, const Vector3& v_T, const Vector3& w_T) {
  Pose M = Pose::Identity();
  M.linear() = rotation_exp(w_T);
  M.translation() = a_T + v_T - M.linear() * a_T;
  return M;
}

}  // namespace

namespace grasp_contact {

AnchorLoad anchor_load(const NeedleAnchor& anchor, const Pose& X_TN_rest, const Pose& X_TN) {
  AnchorLoad load;
  load.displacement_T = X_TN * anchor.p_N - X_TN_rest * anchor.p_N;
  load.rotation_rad = rotation_angle_between(X_TN.linear(), X_TN_rest.linear());
  load.force_n = anchor.translational_stiffness_n_per_m * load.displacement_T.norm();
  load.torque_nm = anchor.rotational_stiffness_nm_per_rad * load.rotation_rad;
  return load;
}

// The closing stroke in the hinge plane: wire centre c0 = (y, rho = z + length) at rest, the
// fingers closing from the half-angle `half0`; K is the spring of the anchor at the wire point
// (force on the wire -K * displacement), absent for a free needle.
Closing simulate_closing(const Eigen::Vector2d& c0, double half0, double r, double mu,
                         double length, const std::optional<Eigen::Matrix2d>& K) {
  Closing out;
  const auto gap = [](const Eigen::Vector2d& c, double half, double sign) {
    // Distance of the centre from the face of finger `sign`, positive inside the wedge.
    return c.y() * std::sin(half) - sign * c.x() * std::cos(half);
  };
  if (c0.y() < 0.0 || gap(c0, half0, 1.0) < 0.0 || gap(c0, half0, -1.0) < 0.0) return out;
  out.between = true;
  double sign = 0.0;  // the finger in contact, 0 for none
  double xi = 0.0;    // contact position along that finger (sticks)
  double rho_c = -1.0;
  for (int k = 0; k <= kClosingSteps; ++k) {
    const double half = half0 * (1.0 - static_cast<double>(k) / kClosingSteps);
    const double sn = std::sin(half);
    const double cs = std::cos(half);
    Eigen::Vector2d c = c0;
    if (sign == 0.0) {
      const bool upper = gap(c0, half, 1.0) < r;
      const bool lower = gap(c0, half, -1.0) < r;
      if (upper && lower) {
        rho_c = c0.norm();
        break;
      }
      if (!upper && !lower) continue;
      sign = upper ? 1.0 : -1.0;
      xi = c0.dot(Eigen::Vector2d(sign * sn, cs));
    }
    const Eigen::Vector2d t(sign * sn, cs);
    const Eigen::Vector2d n(-sign * cs, sn);
    c = xi * t + r * n;
    if (K) {
      const Eigen::Vector2d F = *K * (c - c0);  // the finger's force on the wire
      const double normal = F.dot(n);
      const double tangential = F.dot(t);
      if (normal <= 0.0 && gap(c0, half, sign) >= r) {
        sign = 0.0;  // the spring alone keeps the wire off the finger
        continue;
      }
      if (normal > 0.0 && std::abs(tangential) > mu * normal) {
        const double s = tangential > 0.0 ? 1.0 : -1.0;
        const Eigen::Vector2d q = t - s * mu * n;
        const double den = q.dot(*K * t);
        if (std::abs(den) > 1e-300) xi = q.dot(*K * (c0 - r * n)) / den;
        xi = std::max(xi, 0.0);  // the hinge throat
        c = xi * t + r * n;
      }
    }
    if (xi > length) {
      out.squeezed_out = true;  // slid off the finger's end
      return out;
    }
    if (gap(c, half, -sign) < r) {
      rho_c = c.norm();
      break;
    }
  }
  if (rho_c < 0.0) return out;  // never gripped by both fingers
  // Both fingers touch: the wedge law (the grip dwarfs the spring).
  const double half_contact = std::asin(std::min(1.0, r / rho_c));
  const double rho = std::tan(half_contact) <= mu ? rho_c : r * std::sqrt(1.0 + mu * mu) / mu;
  if (std::sqrt(std::max(rho * rho - r * r, 0.0)) > length) {
    out.squeezed_out = true;
    return out;
  }
  out.trapped = true;
  out.rho_seat_m = rho;
  return out;
}

// The anchor's compliance at the wire point p (in T) restricted to the hinge plane (y, z), as a
// stiffness.
Eigen::Matrix2d hinge_plane_stiffness(const NeedleAnchor& anchor, const Vector3& lever_T) {
  const double ct = 1.0 / anchor.translational_stiffness_n_per_m;
  const double cr = 1.0 / anchor.rotational_stiffness_nm_per_rad;
  const Eigen::Matrix3d C =
      ct * Eigen::Matrix3d::Identity() +
      cr * (lever_T.squaredNorm() * Eigen::Matrix3d::Identity() - lever_T * lever_T.transpose());
  return C.block<2, 2>(1, 1).inverse();
}

// Least-energy rigid motion of the needle about the anchor (free: about the wire point) that puts
// the wire point at s into the closing plane at z_T = z_seat with its tangent in the plane.
// Returns nullopt when it does not converge (a wire square to the closing plane).
std::optional<Pose> seat_needle(const Needle& needle, const Pose& X_TN, double s, double z_seat,
                                const std::optional<NeedleAnchor>& anchor) {
  const double ct = anchor ? 1.0 / anchor->translational_stiffness_n_per_m : 1.0;
  const double cr = anchor ? 1.0 / anchor->rotational_stiffness_nm_per_rad : 1.0;
  Eigen::Matrix<double, 6, 1> w_inv;
  w_inv << ct, ct, ct, cr, cr, cr;
  Pose X = X_TN;
  for (int it = 0; it < kSeatIterations; ++it) {
    const Vector3 p = X * needle.point(s);
    const Vector3 t = X.linear() * needle.tangent(s);
    const Vector3 a = anchor ? Vector3(X * anchor->p_N) : p;
    const Vector3 lever = p - a;
    Eigen::Vector3d b(-p.y(), z_seat - p.z(), -t.y());
    if (b.norm() < 1e-13) return X;
    Eigen::Matrix<double, 3, 6> J = Eigen::Matrix<double, 3, 6>::Zero();
    J(0, 1) = 1.0;
    J(1, 2) = 1.0;
    // d(w x lever) = -[lever]x dw, d(w x t) = -[t]x dw; rows y, z of the first, y of the second.
    Eigen::Matrix3d Lx;
    Lx << 0, -lever.z(), lever.y(), lever.z(), 0, -lever.x(), -lever.y(), lever.x(), 0;
    Eigen::Matrix3d Tx;
    Tx << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
    J.block<1, 3>(0, 3) = -Lx.row(1);
    J.block<1, 3>(1, 3) = -Lx.row(2);
    J.block<1, 3>(2, 3) = -Tx.row(1);
    const Eigen::Matrix3d A = J * w_inv.asDiagonal() * J.transpose();
    if (std::abs(A.determinant()) < 1e-30) return std::nullopt;
    const Eigen::Matrix<double, 6, 1> delta =
        w_inv.asDiagonal() * J.transpose() * A.ldlt().solve(b);
    X = motion_about(a, delta.head<3>(), delta.tail<3>()) * X;
  }
  const Vector3 p = X * needle.point(s);
  const Vector3 t = X.linear() * needle.tangent(s);
  if (std::abs(p.y()) > 1e-9 || std::abs(p.z() - z_seat) > 1e-9 || std::abs(t.y()) > 1e-9) {
    return std::nullopt;
  }
  return X;
}

}  // namespace grasp_contact

double finger_penetration(const Needle& needle, const JawConfig& jaw, double jaw_angle_rad,
                          const Pose& X_TN) {
  return deepest_penetration(needle, jaw, jaw_angle_rad, X_TN).contact.depth_m;
}

FingerPush push_out_of_fingers(const Needle& needle, const JawConfig& jaw, double jaw_angle_rad,
                               const Pose& X_TN_rest, const Pose& X_TN_start,
                               const std::optional<NeedleAnchor>& anchor) {
  FingerPush out;
  out.X_TN = X_TN_start;
  for (int it = 0; it < kPushIterations; ++it) {
    const Deepest d = deepest_penetration(needle, jaw, jaw_angle_rad, out.X_TN);
    if (d.contact.depth_m <= kTouch_m) break;
    out.pushed = true;
    const Vector3& n = d.contact.normal_T;
    const double depth = d.contact.depth_m + kTouch_m;
    if (!anchor) {
      out.X_TN.pretranslate(depth * n);
      continue;
    }
    // Least spring energy motion about the anchor that moves the wire point by `depth` along n.
    const double ct = 1.0 / anchor->translational_stiffness_n_per_m;
    const double cr = 1.0 / anchor->rotational_stiffness_nm_per_rad;
    const Vector3 a = out.X_TN * anchor->p_N;
    const Vector3 lever_cross_n = (d.p_T - a).cross(n);
    const double lambda = depth / (ct + cr * lever_cross_n.squaredNorm());
    out.X_TN = motion_about(a, ct * lambda * n, cr * lambda * lever_cross_n) * out.X_TN;
  }
  if (out.pushed && anchor) {
    const AnchorLoad load = anchor_load(*anchor, X_TN_rest, out.X_TN);
    out.beyond_compliance =
        load.force_n > anchor->slip_force_n || load.torque_nm > anchor->slip_torque_nm;
  }
  return out;
}

}  // namespace needlepick::sim_world
