#include "kdl_psm_chain.h"

#include <kdl/joint.hpp>
#include <kdl/segment.hpp>
#include <stdexcept>

namespace needlepick {
namespace {

// The fixed part that opens a modified-DH row: RotX(α)·TransX(a).
KDL::Frame row_head(const DhRow& row) {
  return KDL::Frame(KDL::Rotation::RotX(row.alpha_rad)) *
         KDL::Frame(KDL::Vector(row.a_m, 0.0, 0.0));
}

// The fixed part that follows the joint: RotZ(θ+offset)·TransZ(d) for a revolute joint,
// RotZ(θ)·TransZ(d+offset) for a prismatic one. Rotation and translation about the same z axis
// commute with the joint motion, so putting the joint first (as KDL does) changes nothing.
KDL::Frame row_tail(const DhRow& row) {
  const bool prismatic = row.type == JointType::kPrismatic;
  const double theta = row.theta_rad + (prismatic ? 0.0 : row.offset);
  const double d = row.d_m + (prismatic ? row.offset : 0.0);
  return KDL::Frame(KDL::Rotation::RotZ(theta)) * KDL::Frame(KDL::Vector(0.0, 0.0, d));
}

KDL::Rotation to_kdl_rotation(const Rotation& R) {
  return KDL::Rotation(R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2), R(2, 0), R(2, 1),
                       R(2, 2));
}

}  // namespace

KDL::Chain make_kdl_psm_chain(const PsmKinematicsConfig& config) {
  KDL::Chain chain;
  chain.addSegment(KDL::Segment("row1_head", KDL::Joint("fixed", KDL::Joint::Fixed),
                                row_head(config.joints[0])));
  for (std::size_t i = 0; i < config.joints.size(); ++i) {
    const DhRow& row = config.joints[i];
    const KDL::Frame next = i + 1 < config.joints.size() ? row_head(config.joints[i + 1])
                                                         : KDL::Frame(to_kdl_rotation(config.R_6K));
    const KDL::Joint joint(
        row.name, row.type == JointType::kPrismatic ? KDL::Joint::TransZ : KDL::Joint::RotZ);
    chain.addSegment(KDL::Segment(row.name, joint, row_tail(row) * next));
  }
  if (chain.getNrOfJoints() != static_cast<unsigned int>(kPsmJointCount)) {
    throw std::logic_error("KDL PSM chain does not have 6 joints");
  }
  return chain;
}

KDL::JntArray kdl_lower_limits(const PsmKinematicsConfig& config) {
  KDL::JntArray q(kPsmJointCount);
  for (unsigned int i = 0; i < kPsmJointCount; ++i) q(i) = config.joints[i].lower;
  return q;
}

KDL::JntArray kdl_upper_limits(const PsmKinematicsConfig& config) {
  KDL::JntArray q(kPsmJointCount);
  for (unsigned int i = 0; i < kPsmJointCount; ++i) q(i) = config.joints[i].upper;
  return q;
}

KDL::Frame to_kdl(const Pose& X) {
  const Vector3 p = X.translation();
  return KDL::Frame(to_kdl_rotation(X.linear()), KDL::Vector(p.x(), p.y(), p.z()));
}

Pose from_kdl(const KDL::Frame& F) {
  Pose X = Pose::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) X.linear()(r, c) = F.M(r, c);
    X.translation()[r] = F.p(r);
  }
  return X;
}

KDL::JntArray to_kdl(const JointPositions& q) {
  KDL::JntArray out(kPsmJointCount);
  out.data = q.vector();
  return out;
}

JointPositions from_kdl(const KDL::JntArray& q) {
  if (q.rows() != static_cast<unsigned int>(kPsmJointCount)) {
    throw std::invalid_argument("KDL joint array does not have 6 joints");
  }
  return JointPositions(Vector6(q.data));
}

Jacobian from_kdl(const KDL::Jacobian& J) {
  if (J.columns() != static_cast<unsigned int>(kPsmJointCount)) {
    throw std::invalid_argument("KDL Jacobian does not have 6 columns");
  }
  return Jacobian(J.data);
}

}  // namespace needlepick
