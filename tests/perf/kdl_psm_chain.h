// The PSM chain of a PsmKinematicsConfig rebuilt in Orocos KDL, so that the benchmark (and its
// unit test) can run KDL's solvers on exactly the kinematics PsmModel implements, and the
// conversions between needlepick's Eigen types and KDL's.
#pragma once

#include <kdl/chain.hpp>
#include <kdl/frames.hpp>
#include <kdl/jacobian.hpp>
#include <kdl/jntarray.hpp>

#include "core/frames.h"
#include "core/joints.h"
#include "kinematics/psm_kinematics_config.h"
#include "kinematics/psm_model.h"

namespace needlepick {

/// KDL chain from R to K. KDL places a segment's joint at the segment root (pose(q) =
/// joint.pose(q) * f_tip), while a modified-DH row starts with its fixed part RotX(α)·TransX(a),
/// so the chain is one fixed leading segment RotX(α1)·TransX(a1), then one segment per joint
/// whose f_tip is RotZ(θ+offset)·TransZ(d) (prismatic: RotZ(θ)·TransZ(d+offset)) followed by
/// the next row's RotX(α)·TransX(a), or by `R_6K` after the last joint. The KDL joint value is
/// therefore exactly needlepick's q, and the tip frame is exactly PsmModel::forward.
KDL::Chain make_kdl_psm_chain(const PsmKinematicsConfig& config);

/// Joint limits of `config` in KDL form (rad, insertion m), for ChainIkSolverPos_NR_JL.
KDL::JntArray kdl_lower_limits(const PsmKinematicsConfig& config);
KDL::JntArray kdl_upper_limits(const PsmKinematicsConfig& config);

KDL::Frame to_kdl(const Pose& X);
Pose from_kdl(const KDL::Frame& F);
KDL::JntArray to_kdl(const JointPositions& q);
JointPositions from_kdl(const KDL::JntArray& q);
/// KDL Jacobians are [v; ω] like needlepick's, so this is a plain copy.
Jacobian from_kdl(const KDL::Jacobian& J);

}  // namespace needlepick
