// The Orocos KDL chain that tests/perf/ik_bench runs KDL's solvers on must be PsmModel's chain
// exactly; otherwise the side-by-side figures would compare different robots.
#include <catch2/catch.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainjnttojacsolver.hpp>
#include <random>

#include "kdl_psm_chain.h"
#include "kinematics/psm_model.h"
#include "support/shipped_config.h"

using namespace needlepick;

namespace {

const PsmKinematicsConfig& shipped_config() {
  static const PsmKinematicsConfig c =
      load_psm_kinematics(default_psm_kinematics_path(shipped_config_dir()));
  return c;
}

// Uniform over the full joint ranges: FK and Jacobians must agree everywhere, not only where IK
// is allowed.
JointPositions random_joints(const PsmKinematicsConfig& config, std::mt19937_64& rng) {
  JointPositions q;
  for (int i = 0; i < kPsmJointCount; ++i) {
    const DhRow& row = config.joints[static_cast<std::size_t>(i)];
    q[i] = std::uniform_real_distribution<double>(row.lower, row.upper)(rng);
  }
  return q;
}

// A different robot with every DH number, offset and the tooltip rotation perturbed, so that a
// chain builder that hard-coded any of the shipped values would fail.
PsmKinematicsConfig perturbed_config(std::mt19937_64& rng) {
  PsmKinematicsConfig c = shipped_config();
  std::uniform_real_distribution<double> small(-0.3, 0.3);
  for (DhRow& row : c.joints) {
    row.alpha_rad += small(rng);
    row.a_m += 0.1 * small(rng);
    row.theta_rad += small(rng);
    row.d_m += 0.1 * small(rng);
    row.offset += row.type == JointType::kPrismatic ? 0.1 * small(rng) : small(rng);
  }
  c.R_6K = c.R_6K * Eigen::AngleAxisd(small(rng), Vector3(small(rng), 1.0, small(rng)).normalized())
                        .toRotationMatrix();
  return c;
}

void check_fk_and_jacobian(const PsmKinematicsConfig& config, std::mt19937_64& rng) {
  const PsmModel model(config);
  const KDL::Chain chain = make_kdl_psm_chain(config);
  KDL::ChainFkSolverPos_recursive fk(chain);
  KDL::ChainJntToJacSolver jac(chain);
  REQUIRE(chain.getNrOfJoints() == static_cast<unsigned int>(kPsmJointCount));

  for (int sample = 0; sample < 20; ++sample) {
    const JointPositions q = random_joints(config, rng);
    const KDL::JntArray q_kdl = to_kdl(q);

    KDL::Frame F;
    REQUIRE(fk.JntToCart(q_kdl, F) >= 0);
    const Pose X_kdl = from_kdl(F);
    const Pose X_RK = model.forward(q);
    INFO("q = " << q.vector().transpose());
    CHECK((X_kdl.translation() - X_RK.translation()).norm() < 1e-12);
    CHECK((X_kdl.linear() - X_RK.linear()).cwiseAbs().maxCoeff() < 1e-12);

    // KDL's Jacobian has its reference point at the end frame's origin and is expressed in the
    // base frame: PsmModel's geometric Jacobian.
    KDL::Jacobian J(chain.getNrOfJoints());
    REQUIRE(jac.JntToJac(q_kdl, J) >= 0);
    CHECK((from_kdl(J) - model.jacobian_geometric(q)).cwiseAbs().maxCoeff() < 1e-12);
  }
}

}  // namespace

TEST_CASE("KDL chain FK and Jacobian equal PsmModel's", "[kinematics][kdl][property]") {
  std::mt19937_64 rng(GENERATE(range(1, 11)));
  SECTION("the shipped Large Needle Driver") { check_fk_and_jacobian(shipped_config(), rng); }
  SECTION("a perturbed chain: the builder reads every field of the config") {
    check_fk_and_jacobian(perturbed_config(rng), rng);
  }
}

TEST_CASE("KDL chain reproduces the dVRK known value", "[kinematics][kdl]") {
  // q = 0 with insertion 0.12 m puts K on the shaft at z = -0.1135 m.
  const KDL::Chain chain = make_kdl_psm_chain(shipped_config());
  KDL::ChainFkSolverPos_recursive fk(chain);
  KDL::Frame F;
  REQUIRE(fk.JntToCart(to_kdl(JointPositions{0.0, 0.0, 0.12, 0.0, 0.0, 0.0}), F) >= 0);
  CHECK(F.p.x() == Approx(0.0).margin(1e-12));
  CHECK(F.p.y() == Approx(0.0).margin(1e-12));
  CHECK(F.p.z() == Approx(-0.1135).margin(1e-12));
  CHECK(F.M.UnitZ().z() == Approx(-1.0).margin(1e-12));
}

TEST_CASE("KDL limits and conversions", "[kinematics][kdl]") {
  const KDL::JntArray lo = kdl_lower_limits(shipped_config());
  const KDL::JntArray hi = kdl_upper_limits(shipped_config());
  for (unsigned int i = 0; i < static_cast<unsigned int>(kPsmJointCount); ++i) {
    CHECK(lo(i) == shipped_config().joints[i].lower);
    CHECK(hi(i) == shipped_config().joints[i].upper);
  }
  const Pose X = PsmModel(shipped_config()).forward(JointPositions{0.3, -0.2, 0.1, 1.0, 0.4, -0.5});
  CHECK((from_kdl(to_kdl(X)).matrix() - X.matrix()).cwiseAbs().maxCoeff() == 0.0);
}
