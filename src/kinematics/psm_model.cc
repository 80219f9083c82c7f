#include "kinematics/psm_model.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>

namespace needlepick {
namespace {

constexpr double kPi = std::numbers::pi;

Eigen::AngleAxisd rot_x(double a) { return Eigen::AngleAxisd(a, Vector3::UnitX()); }
Eigen::AngleAxisd rot_z(double a) { return Eigen::AngleAxisd(a, Vector3::UnitZ()); }

std::string describe_joint_value(const DhRow& row, double q) {
  std::ostringstream s;
  s.precision(6);
  const char* unit = row.type == JointType::kPrismatic ? " m" : " rad";
  s << row.name << " = " << q << unit << " is outside [" << row.lower << ", " << row.upper << "]";
  return s.str();
}

// Distance between joint vectors for choosing the solution nearest the seed; the insertion is
// weighted so that 1 cm counts like 0.1 rad.
double joint_distance(const JointPositions& a, const JointPositions& b) {
  Vector6 d = a.vector() - b.vector();
  d[kInsertionJoint] *= 10.0;
  return d.norm();
}

}  // namespace

std::string_view ik_method_name(IkMethod method) {
  return method == IkMethod::kClosedForm ? "closed_form" : "damped_least_squares";
}

PsmModel::PsmModel(PsmKinematicsConfig config) : config_(std::move(config)) {
  X_6K_ = Pose::Identity();
  X_6K_.linear() = config_.R_6K;
}

Pose PsmModel::row_transform(int i, double q) const {
  const DhRow& row = config_.joints[static_cast<std::size_t>(i)];
  Pose X = Pose::Identity();
  X.rotate(rot_x(row.alpha_rad));
  X.translate(Vector3(row.a_m, 0.0, 0.0));
  if (row.type == JointType::kRevolute) {
    X.rotate(rot_z(row.theta_rad + row.offset + q));
    X.translate(Vector3(0.0, 0.0, row.d_m));
  } else {
    X.rotate(rot_z(row.theta_rad));
    X.translate(Vector3(0.0, 0.0, row.d_m + row.offset + q));
  }
  return X;
}

std::array<Pose, kPsmJointCount + 1> PsmModel::frames(const JointPositions& q) const {
  std::array<Pose, kPsmJointCount + 1> out;
  Pose X = Pose::Identity();
  for (int i = 0; i < kPsmJointCount; ++i) {
    X = X * row_transform(i, q[i]);
    out[static_cast<std::size_t>(i)] = X;
  }
  out[kPsmJointCount] = X * X_6K_;
  return out;
}

Pose PsmModel::forward(const JointPositions& q) const { return frames(q)[kPsmJointCount]; }

Pose PsmModel::forward_tool_tip(const JointPositions& q) const {
  Pose X_RT = forward(q);
  X_RT.translate(Vector3(0.0, 0.0, config_.jaw_tip_offset_m));
  return X_RT;
}

Jacobian PsmModel::jacobian_geometric(const JointPositions& q) const {
  const auto X = frames(q);
  const Vector3 p_K = X[kPsmJointCount].translation();
  Jacobian J;
  for (int i = 0; i < kPsmJointCount; ++i) {
    const Pose& Xi = X[static_cast<std::size_t>(i)];
    const Vector3 z = Xi.linear().col(2);
    if (config_.joints[static_cast<std::size_t>(i)].type == JointType::kRevolute) {
      J.col(i) << z.cross(p_K - Xi.translation()), z;
    } else {
      J.col(i) << z, Vector3::Zero();
    }
  }
  return J;
}

Jacobian PsmModel::jacobian_spatial(const JointPositions& q) const {
  const auto X = frames(q);
  Jacobian J;
  for (int i = 0; i < kPsmJointCount; ++i) {
    const Pose& Xi = X[static_cast<std::size_t>(i)];
    const Vector3 z = Xi.linear().col(2);
    if (config_.joints[static_cast<std::size_t>(i)].type == JointType::kRevolute) {
      J.col(i) << Xi.translation().cross(z), z;
    } else {
      J.col(i) << z, Vector3::Zero();
    }
  }
  return J;
}

Jacobian PsmModel::jacobian_body(const JointPositions& q) const {
  const Rotation R_KR = forward(q).linear().transpose();
  const Jacobian Jg = jacobian_geometric(q);
  Jacobian J;
  J.topRows<3>() = R_KR * Jg.topRows<3>();
  J.bottomRows<3>() = R_KR * Jg.bottomRows<3>();
  return J;
}

Status PsmModel::check_limits(const JointPositions& q, double tolerance) const {
  for (int i = 0; i < kPsmJointCount; ++i) {
    const DhRow& row = config_.joints[static_cast<std::size_t>(i)];
    if (!std::isfinite(q[i])) {
      return {StatusCode::kInvalidArgument, row.name + " is not finite"};
    }
    if (q[i] < row.lower - tolerance || q[i] > row.upper + tolerance) {
      return {StatusCode::kUnreachable, describe_joint_value(row, q[i])};
    }
  }
  return Status::ok();
}

Status PsmModel::check_rcm(const JointPositions& q) const {
  if (q[kInsertionJoint] < config_.rcm.min_insertion_ik_m) {
    std::ostringstream s;
    s << "insertion " << q[kInsertionJoint] << " m is below the RCM safety minimum "
      << config_.rcm.min_insertion_ik_m << " m";
    return {StatusCode::kUnsafe, s.str()};
  }
  return Status::ok();
}

JointPositions PsmModel::clamp_to_limits(const JointPositions& q) const {
  JointPositions out = q;
  for (int i = 0; i < kPsmJointCount; ++i) {
    const DhRow& row = config_.joints[static_cast<std::size_t>(i)];
    out[i] = std::clamp(q[i], row.lower, row.upper);
  }
  return out;
}

Status PsmModel::check_goal(const Pose& X_RK) const {
  if (!is_rigid_transform(X_RK.matrix(), 1e-6)) {
    return {StatusCode::kInvalidArgument,
            "pose is not a rigid transform (rotation not orthonormal with det +1, last row not "
            "[0 0 0 1], or not finite)"};
  }
  if (X_RK.translation().norm() < config_.rcm.min_goal_distance_m) {
    std::ostringstream s;
    s << "goal is " << X_RK.translation().norm() * 1000.0 << " mm from the RCM (minimum "
      << config_.rcm.min_goal_distance_m * 1000.0 << " mm)";
    return {StatusCode::kUnsafe, s.str()};
  }
  return Status::ok();
}

std::vector<ArmSolution> PsmModel::arm_solutions(const Vector3& p) const {
  // Wrist point (frame 4 origin) of the PSM: p = s·u(q1, q2), with
  //   u = (sin q1 cos q2, -sin q2, -cos q1 cos q2)
  // and s = d3 + offset3 + q3 + d4 the signed distance along the shaft. The paper prints this
  // with arcsin and loose signs; atan2 gives every branch exactly. For each sign of s there are
  // two (q1, q2) pairs: (q1, q2) and (q1 + π, π - q2).
  const DhRow& ins = config_.joints[kInsertionJoint];
  const double shaft_offset = ins.d_m + ins.offset + config_.joints[kRollJoint].d_m;
  const double r = p.norm();
  const double rho = std::hypot(p.x(), p.z());
  std::vector<ArmSolution> out;
  auto add = [&](const std::string& name, double q1, double q2, double s) {
    out.push_back({name, wrap_angle(q1), wrap_angle(q2), s - shaft_offset});
    const std::string twin = name.back() == '\'' ? name.substr(0, name.size() - 1) : name + "'";
    out.push_back({twin, wrap_angle(q1 + kPi), wrap_angle(kPi - q2), s - shaft_offset});
  };
  // Named as in the paper: θ^B inserts the instrument (+|p|) and is the one within limits;
  // θ^A (pitch + π, insertion -|p|) is our "A", its twin "A'".
  add("B", std::atan2(p.x(), -p.z()), std::atan2(-p.y(), rho), r);
  add("A'", std::atan2(-p.x(), p.z()), std::atan2(p.y(), rho), -r);
  return out;
}

Result<IkSolution> PsmModel::finish_solution(const Pose& X_RK, JointPositions q, IkMethod method,
                                             std::string branch, int iterations) const {
  const Pose X = forward(q);
  IkSolution s;
  s.joints = q;
  s.position_error_m = (X.translation() - X_RK.translation()).norm();
  s.rotation_error_rad = rotation_angle_between(X.linear(), X_RK.linear());
  s.method = method;
  s.branch = std::move(branch);
  s.iterations = iterations;
  return s;
}

Result<IkSolution> PsmModel::inverse_closed_form(const Pose& X_RK,
                                                 const JointPositions& seed) const {
  if (Status st = check_goal(X_RK); !st) return st;
  const DhRow& yaw_row = config_.joints[5];
  if (yaw_row.a_m <= 0.0) {
    return Status{StatusCode::kUnavailable,
                  "closed-form IK needs a positive pitch-to-yaw length (joints/5/a)"};
  }
  const Rotation& R_RK = X_RK.linear();
  const Vector3 p6 = X_RK.translation();
  // Wrist yaw axis (z of frame 6) and the wrist pitch point. The pitch-to-yaw link (along x5) is
  // perpendicular to the yaw axis, and x5, the shaft and the yaw axis all lie in the plane normal
  // to the pitch axis, so projecting the direction to the RCM onto the plane normal to the yaw
  // axis gives -x5 exactly (for |wrist pitch| < 90°, which the limits guarantee).
  const Vector3 z6 = R_RK * config_.R_6K.transpose() * Vector3::UnitZ();
  const Vector3 to_rcm = -p6;
  const Vector3 v_perp = to_rcm - to_rcm.dot(z6) * z6;
  if (v_perp.norm() < 1e-9) {
    return Status{StatusCode::kUnreachable,
                  "wrist yaw axis passes through the RCM: the wrist point is undefined"};
  }
  const Vector3 p5 = p6 + yaw_row.a_m * v_perp.normalized();
  const Vector3 x5 = (p6 - p5) / yaw_row.a_m;
  const Vector3 z5 = x5.cross(z6);

  const DhRow& roll_row = config_.joints[kRollJoint];
  const DhRow& pitch_row = config_.joints[4];
  std::vector<IkSolution> accepted;
  std::string reasons;
  for (const ArmSolution& arm : arm_solutions(p5)) {
    JointPositions q;
    q[0] = arm.outer_yaw_rad;
    q[1] = arm.outer_pitch_rad;
    q[2] = arm.insertion_m;
    const Pose X_R3 = row_transform(0, q[0]) * row_transform(1, q[1]) * row_transform(2, q[2]);

    // Roll: the pitch axis in frame 4 is RotZ(roll)·RotX(alpha5)·ez.
    const Vector3 z5_in_4 = (X_R3 * row_transform(kRollJoint, 0.0)).linear().transpose() * z5;
    const Vector3 w = rot_x(pitch_row.alpha_rad) * Vector3::UnitZ();
    double roll = std::atan2(z5_in_4.y(), z5_in_4.x()) - std::atan2(w.y(), w.x());
    roll = nearest_equivalent_angle(roll, seed[kRollJoint]);
    if (roll > roll_row.upper) roll -= 2.0 * kPi;
    if (roll < roll_row.lower) roll += 2.0 * kPi;
    q[kRollJoint] = roll;
    const Pose X_R4 = X_R3 * row_transform(kRollJoint, roll);

    // Wrist pitch: x5 in the frame reached before the pitch rotation.
    const double pitch_zero = -(pitch_row.theta_rad + pitch_row.offset);
    const Vector3 x5_in_4a = (X_R4 * row_transform(4, pitch_zero)).linear().transpose() * x5;
    q[4] = wrap_angle(std::atan2(x5_in_4a.y(), x5_in_4a.x()) + pitch_zero);
    const Pose X_R5 = X_R4 * row_transform(4, q[4]);

    // Wrist yaw: the remaining rotation about z6.
    const double yaw_zero = -(yaw_row.theta_rad + yaw_row.offset);
    const Rotation M =
        (X_R5 * row_transform(5, yaw_zero)).linear().transpose() * R_RK * config_.R_6K.transpose();
    q[5] = wrap_angle(std::atan2(M(1, 0), M(0, 0)) + yaw_zero);

    Status st = check_limits(q);
    if (st) st = check_rcm(q);
    if (!st) {
      reasons += (reasons.empty() ? "" : "; ") + arm.branch + ": " + st.message();
      continue;
    }
    accepted.push_back(*finish_solution(X_RK, q, IkMethod::kClosedForm, arm.branch, 0));
  }
  if (accepted.empty()) {
    return Status{StatusCode::kUnreachable, "no analytic branch within limits (" + reasons + ")"};
  }
  const IkSolution* best = &accepted.front();
  for (const IkSolution& s : accepted) {
    if (joint_distance(s.joints, seed) < joint_distance(best->joints, seed)) best = &s;
  }
  return *best;
}

Result<IkSolution> PsmModel::inverse_dls(const Pose& X_RK, const JointPositions& seed) const {
  if (Status st = check_goal(X_RK); !st) return st;
  if (!seed.all_finite()) return Status{StatusCode::kInvalidArgument, "seed is not finite"};
  const DlsOptions& o = config_.dls;
  JointPositions q = clamp_to_limits(seed);
  const double lambda2 = o.damping * o.damping;
  int iterations = 0;
  for (; iterations < o.max_iterations; ++iterations) {
    const Pose X = forward(q);
    Twist e;
    e << X_RK.translation() - X.translation(), rotation_log(X_RK.linear() * X.linear().transpose());
    if (e.head<3>().norm() < o.position_tolerance_m &&
        e.tail<3>().norm() < o.rotation_tolerance_rad)
      break;
    const Jacobian J = jacobian_geometric(q);
    const Eigen::Matrix<double, 6, 6> A =
        J * J.transpose() + lambda2 * Eigen::Matrix<double, 6, 6>::Identity();
    Vector6 dq = J.transpose() * A.ldlt().solve(e);
    // Cap the step (insertion metres weighted x10 like radians/10) so that far seeds do not
    // overshoot into the limits.
    Vector6 weighted = dq;
    weighted[kInsertionJoint] *= 10.0;
    const double largest = weighted.cwiseAbs().maxCoeff();
    if (largest > o.max_step) dq *= o.max_step / largest;
    q = clamp_to_limits(JointPositions(q.vector() + dq));
  }
  q[kRollJoint] = nearest_equivalent_angle(q[kRollJoint], seed[kRollJoint]);
  if (q[kRollJoint] > config_.joints[kRollJoint].upper) q[kRollJoint] -= 2.0 * kPi;
  if (q[kRollJoint] < config_.joints[kRollJoint].lower) q[kRollJoint] += 2.0 * kPi;

  Result<IkSolution> s = finish_solution(X_RK, q, IkMethod::kDampedLeastSquares, "", iterations);
  if (s->position_error_m > config_.acceptance_position_m ||
      s->rotation_error_rad > config_.acceptance_rotation_rad) {
    std::ostringstream m;
    m << "damped least squares did not reach the pose within limits after " << iterations
      << " iterations (residual " << s->position_error_m * 1000.0 << " mm, "
      << s->rotation_error_rad << " rad)";
    return Status{StatusCode::kUnreachable, m.str()};
  }
  if (Status st = check_limits(q); !st) return st;
  if (Status st = check_rcm(q); !st) return st;
  return s;
}

Result<IkSolution> PsmModel::inverse(const Pose& X_RK, const JointPositions& seed) const {
  Result<IkSolution> cf = inverse_closed_form(X_RK, seed);
  if (cf) {
    if (cf->position_error_m <= config_.acceptance_position_m &&
        cf->rotation_error_rad <= config_.acceptance_rotation_rad) {
      return cf;
    }
    Result<IkSolution> polished = inverse_dls(X_RK, cf->joints);
    if (polished) return polished;
    std::ostringstream m;
    m << "closed form left a residual of " << cf->position_error_m * 1000.0 << " mm / "
      << cf->rotation_error_rad << " rad and polishing failed: " << polished.status().message();
    return Status{StatusCode::kUnreachable, m.str()};
  }
  if (cf.status().code() == StatusCode::kInvalidArgument) return cf;
  Result<IkSolution> dls = inverse_dls(X_RK, seed);
  if (dls) return dls;
  return Status{
      cf.status().code() == StatusCode::kUnavailable ? dls.status().code() : cf.status().code(),
      cf.status().message() + "; " + dls.status().message()};
}

}  // namespace needlepick
