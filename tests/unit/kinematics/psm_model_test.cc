#include "kinematics/psm_model.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <random>

#include "support/shipped_config.h"

using namespace needlepick;

namespace {

const PsmModel& model() {
  static const PsmModel m(load_psm_kinematics(default_psm_kinematics_path(shipped_config_dir())));
  return m;
}

// Random joints within limits, keeping the insertion past the RCM safety minimum and the wrist
// away from its limits by a margin so that every closed-form branch choice is unambiguous.
JointPositions random_joints(std::mt19937_64& rng, double margin = 0.02) {
  JointPositions q;
  for (int i = 0; i < kPsmJointCount; ++i) {
    const DhRow& row = model().config().joints[static_cast<std::size_t>(i)];
    double lo = row.lower + margin;
    double hi = row.upper - margin;
    if (i == kInsertionJoint) {
      lo = model().config().rcm.min_insertion_ik_m + 0.005;
      hi = row.upper - 0.005;
    }
    q[i] = std::uniform_real_distribution<double>(lo, hi)(rng);
  }
  return q;
}

double position_error(const Pose& a, const Pose& b) {
  return (a.translation() - b.translation()).norm();
}
double rotation_error(const Pose& a, const Pose& b) {
  return rotation_angle_between(a.linear(), b.linear());
}

}  // namespace

TEST_CASE("FK matches the dVRK known values", "[kinematics]") {
  SECTION("q = 0, insertion 0.12 m: K on the shaft at z = -0.1135 m, shaft along -z") {
    const JointPositions q{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};
    const Pose X_RK = model().forward(q);
    CHECK(X_RK.translation().x() == Approx(0.0).margin(1e-12));
    CHECK(X_RK.translation().y() == Approx(0.0).margin(1e-12));
    CHECK(X_RK.translation().z() == Approx(-0.1135).margin(1e-12));
    // The jaw tip is 10.2 mm further out along the shaft: K's z points out of the shaft (-z of R).
    const Pose X_RT = model().forward_tool_tip(q);
    CHECK(X_RT.translation().z() == Approx(-0.1135 - 0.0102).margin(1e-12));
    CHECK(X_RK.linear().col(2).z() == Approx(-1.0).margin(1e-12));
    CHECK(is_rotation(X_RK.linear(), 1e-12));
  }
  SECTION("outer yaw swings the shaft towards +x, outer pitch towards -y") {
    const Pose yawed = model().forward(JointPositions{0.3, 0.0, 0.12, 0.0, 0.0, 0.0});
    CHECK(yawed.translation().x() > 0.0);
    CHECK(yawed.translation().y() == Approx(0.0).margin(1e-12));
    const Pose pitched = model().forward(JointPositions{0.0, 0.3, 0.12, 0.0, 0.0, 0.0});
    CHECK(pitched.translation().y() < 0.0);
    CHECK(pitched.translation().x() == Approx(0.0).margin(1e-12));
  }
  SECTION("insertion moves K along the shaft one for one") {
    const Pose a = model().forward(JointPositions{0.2, -0.3, 0.10, 0.5, 0.2, -0.1});
    const Pose b = model().forward(JointPositions{0.2, -0.3, 0.15, 0.5, 0.2, -0.1});
    CHECK(position_error(a, b) == Approx(0.05).margin(1e-12));
  }
  SECTION("roll leaves the wrist point in place") {
    const auto fa = model().frames(JointPositions{0.2, -0.3, 0.10, 0.0, 0.4, 0.2});
    const auto fb = model().frames(JointPositions{0.2, -0.3, 0.10, 1.7, 0.4, 0.2});
    CHECK((fa[3].translation() - fb[3].translation()).norm() < 1e-12);
  }
}

TEST_CASE("Jacobians agree with finite differences", "[kinematics][property]") {
  std::mt19937_64 rng(GENERATE(range(1, 21)));
  const JointPositions q = random_joints(rng);
  const double h = 1e-7;
  const Pose X0 = model().forward(q);
  const Jacobian Jg = model().jacobian_geometric(q);
  const Jacobian Js = model().jacobian_spatial(q);
  const Jacobian Jb = model().jacobian_body(q);
  for (int i = 0; i < kPsmJointCount; ++i) {
    JointPositions qp = q;
    JointPositions qm = q;
    qp[i] += h;
    qm[i] -= h;
    const Pose Xp = model().forward(qp);
    const Pose Xm = model().forward(qm);
    // Geometric: dp/dq and the rotation rate in R.
    const Vector3 v = (Xp.translation() - Xm.translation()) / (2 * h);
    const Vector3 w = rotation_log(Xp.linear() * Xm.linear().transpose()) / (2 * h);
    CHECK((v - Jg.col(i).head<3>()).norm() < 1e-6);
    CHECK((w - Jg.col(i).tail<3>()).norm() < 1e-6);
    // Spatial: (X_dot X^-1)^vee.
    const Eigen::Matrix4d X_dot = (Xp.matrix() - Xm.matrix()) / (2 * h);
    const Eigen::Matrix4d S = X_dot * X0.inverse().matrix();
    const Vector3 vs = S.topRightCorner<3, 1>();
    const Vector3 ws(S(2, 1), S(0, 2), S(1, 0));
    CHECK((vs - Js.col(i).head<3>()).norm() < 1e-6);
    CHECK((ws - Js.col(i).tail<3>()).norm() < 1e-6);
    // Body: (X^-1 X_dot)^vee.
    const Eigen::Matrix4d B = X0.inverse().matrix() * X_dot;
    const Vector3 vb = B.topRightCorner<3, 1>();
    const Vector3 wb(B(2, 1), B(0, 2), B(1, 0));
    CHECK((vb - Jb.col(i).head<3>()).norm() < 1e-6);
    CHECK((wb - Jb.col(i).tail<3>()).norm() < 1e-6);
  }
}

TEST_CASE("Closed-form IK round trip: FK(IK(FK(q))) = FK(q)", "[kinematics][property]") {
  std::mt19937_64 rng(GENERATE(range(100, 400)));
  const JointPositions q = random_joints(rng);
  const Pose X = model().forward(q);
  const JointPositions seed = random_joints(rng);
  const Result<IkSolution> s = model().inverse_closed_form(X, seed);
  REQUIRE(s.is_ok());
  const Pose Xs = model().forward(s->joints);
  CHECK(position_error(X, Xs) < 1e-6);
  CHECK(rotation_error(X, Xs) < 1e-6);
  CHECK(s->branch == "B");
  // Within limits, the solution is the original joints (the roll equals q mod 2π).
  for (int i = 0; i < kPsmJointCount; ++i) {
    if (i == kRollJoint) {
      CHECK(std::abs(wrap_angle(s->joints[i] - q[i])) < 1e-6);
    } else {
      CHECK(s->joints[i] == Approx(q[i]).margin(1e-6));
    }
  }
  CHECK(model().check_limits(s->joints).is_ok());
}

TEST_CASE("DLS IK round trip from a nearby seed", "[kinematics][property]") {
  std::mt19937_64 rng(GENERATE(range(500, 600)));
  const JointPositions q = random_joints(rng, 0.1);
  const Pose X = model().forward(q);
  JointPositions seed = q;
  for (int i = 0; i < kPsmJointCount; ++i) {
    seed[i] += std::uniform_real_distribution<double>(-0.1, 0.1)(rng) * (i == 2 ? 0.1 : 1.0);
  }
  const Result<IkSolution> s = model().inverse_dls(X, model().clamp_to_limits(seed));
  REQUIRE(s.is_ok());
  const Pose Xs = model().forward(s->joints);
  CHECK(position_error(X, Xs) < 1e-6);
  CHECK(rotation_error(X, Xs) < 1e-6);
  CHECK(s->method == IkMethod::kDampedLeastSquares);
}

TEST_CASE("IK chooses the roll nearest the seed modulo 2 pi", "[kinematics]") {
  // Roll limits are ±4.54 rad, so -2.0 and -2.0 + 2π = 4.28 are both reachable.
  const JointPositions q{0.1, -0.2, 0.14, -2.0, 0.3, -0.2};
  const Pose X = model().forward(q);
  JointPositions seed = q;
  seed[kRollJoint] = 4.2;
  const Result<IkSolution> cf = model().inverse_closed_form(X, seed);
  REQUIRE(cf.is_ok());
  CHECK(cf->joints[kRollJoint] == Approx(-2.0 + 2.0 * M_PI).margin(1e-6));
  const Result<IkSolution> dls = model().inverse_dls(X, seed);
  REQUIRE(dls.is_ok());
  CHECK(dls->joints[kRollJoint] == Approx(-2.0 + 2.0 * M_PI).margin(1e-6));
  seed[kRollJoint] = -1.5;
  CHECK(model().inverse_closed_form(X, seed)->joints[kRollJoint] == Approx(-2.0).margin(1e-6));
}

TEST_CASE("Both analytic branches reproduce the wrist point", "[kinematics][property]") {
  std::mt19937_64 rng(GENERATE(range(700, 750)));
  const JointPositions q = random_joints(rng);
  const Vector3 p4 = model().frames(q)[3].translation();
  const std::vector<ArmSolution> arms = model().arm_solutions(p4);
  REQUIRE(arms.size() == 4);
  int within_limits = 0;
  for (const ArmSolution& a : arms) {
    const JointPositions qa{a.outer_yaw_rad, a.outer_pitch_rad, a.insertion_m, 0.0, 0.0, 0.0};
    CHECK((model().frames(qa)[3].translation() - p4).norm() < 1e-9);
    if (model().check_limits(qa).is_ok() && model().check_rcm(qa).is_ok()) ++within_limits;
  }
  // Only branch B keeps the instrument inserted and within the yaw/pitch limits (the paper's
  // "the solution B was selected in order to respect joints limit").
  CHECK(within_limits == 1);
}

TEST_CASE("IK refuses unreachable and unsafe goals with a reason", "[kinematics]") {
  const JointPositions seed{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};
  SECTION("outer pitch beyond its limit") {
    const Pose X = model().forward(JointPositions{0.0, 1.2, 0.12, 0.0, 0.0, 0.0});
    const auto r = model().inverse(X, seed);
    REQUIRE_FALSE(r.is_ok());
    CHECK(r.status().code() == StatusCode::kUnreachable);
    CHECK_THAT(r.status().message(), Catch::Contains("pitch"));
  }
  SECTION("wrist pitch beyond its limit") {
    const Pose X = model().forward(JointPositions{0.0, 0.0, 0.12, 0.0, 1.5, 0.0});
    const auto r = model().inverse(X, seed);
    REQUIRE_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Catch::Contains("wrist_pitch"));
  }
  SECTION("insertion too shallow for the RCM rule") {
    const Pose X = model().forward(JointPositions{0.1, 0.1, 0.03, 0.0, 0.0, 0.0});
    const auto r = model().inverse(X, seed);
    REQUIRE_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Catch::Contains("RCM"));
  }
  SECTION("goal within 1 mm of the RCM") {
    Pose X = Pose::Identity();
    X.translation() = Vector3(0.0002, 0.0, -0.0005);
    const auto r = model().inverse(X, seed);
    REQUIRE_FALSE(r.is_ok());
    CHECK(r.status().code() == StatusCode::kUnsafe);
  }
  SECTION("insertion beyond its stroke") {
    const Pose X = model().forward(JointPositions{0.0, 0.0, 0.30, 0.0, 0.0, 0.0});
    const auto r = model().inverse(X, seed);
    REQUIRE_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Catch::Contains("insertion"));
  }
  SECTION("not a rigid transform") {
    Pose X = model().forward(seed);
    X.matrix()(0, 0) = 2.0;
    const auto r = model().inverse(X, seed);
    REQUIRE_FALSE(r.is_ok());
    CHECK(r.status().code() == StatusCode::kInvalidArgument);
  }
  SECTION("NaN") {
    Pose X = model().forward(seed);
    X.matrix()(1, 3) = std::nan("");
    CHECK(model().inverse(X, seed).status().code() == StatusCode::kInvalidArgument);
    CHECK(model().inverse_dls(X, seed).status().code() == StatusCode::kInvalidArgument);
  }
}

TEST_CASE("Limits checks name the joint", "[kinematics]") {
  const Status st = model().check_limits(JointPositions{0.0, 0.0, 0.5, 0.0, 0.0, 0.0});
  CHECK(st.code() == StatusCode::kUnreachable);
  CHECK_THAT(st.message(), Catch::Contains("insertion"));
  CHECK(model().check_limits(JointPositions{0.0, 0.0, 0.1, 0.0, 0.0, 0.0}).is_ok());
  const Status nan = model().check_limits(JointPositions{0.0, std::nan(""), 0.1, 0.0, 0.0, 0.0});
  CHECK(nan.code() == StatusCode::kInvalidArgument);
}
