// Grasp verification after the lift: risen straight up by about the lift is a grasp; moved
// sideways, not risen, or risen too far is not; no view waits, then gives up.
#include <catch2/catch.hpp>

#include "control/grasp_verifier.h"

using namespace needlepick;
using namespace needlepick::control;

namespace {

constexpr double kLift_m = 0.01;
constexpr double kMaxAge_s = 0.2;

Pose verifier_X_RE() {
  Pose X = Pose::Identity();
  X.linear() = Eigen::AngleAxisd(0.4, Vector3::UnitY()).toRotationMatrix();
  X.translation() = Vector3(0.01, 0.02, 0.2);
  return X;
}

struct VerifierFixture {
  NeedleModel needle;
  Pose X_RE = verifier_X_RE();
  Vector3 up_R = Vector3(0.1, 0.0, 1.0).normalized();
  Pose X_RN = Pose(Eigen::Translation3d(0.0, 0.05, -0.1));
  GraspVerifier verifier{needle, X_RE, up_R, kLift_m, kMaxAge_s};
  Timestamp lifted_at = from_seconds(5.0);

  /// The needle's markers in a frame at `stamp`, the needle shifted by `d_R` from the plan's.
  PerceptionOutput frame(Timestamp stamp, const Vector3& d_R, bool valid = true) const {
    PerceptionOutput p;
    p.capture_stamp = stamp;
    for (const MarkerId id : kAllMarkers) {
      Marker3d& m = p.markers_E[index_of(id)];
      m.valid = valid;
      m.p_E = X_RE.inverse() * (X_RN * needle.marker_N(id) + d_R);
    }
    return p;
  }
  GraspVerdict check_at(double after_s, const Vector3& d_R) const {
    const Timestamp now = lifted_at + from_seconds(after_s);
    const PerceptionOutput p = frame(now, d_R);
    return verifier.check(now, &p, lifted_at);
  }
};

}  // namespace

TEST_CASE("grasp verifier: risen with the jaws is a grasp, anything else is not",
          "[control][grasp_verify]") {
  VerifierFixture f;
  const PerceptionOutput at_closure = f.frame(f.lifted_at - from_seconds(1.0), Vector3::Zero());
  f.verifier.arm(&at_closure, f.X_RN);
  const Vector3 side = f.up_R.cross(Vector3::UnitX()).normalized();
  CHECK(f.check_at(0.1, kLift_m * f.up_R) == GraspVerdict::kLifted);
  CHECK(f.check_at(0.1, 0.6 * kLift_m * f.up_R) == GraspVerdict::kLifted);
  CHECK(f.check_at(0.1, Vector3::Zero()) == GraspVerdict::kNotLifted);
  CHECK(f.check_at(0.1, 0.4 * kLift_m * f.up_R) == GraspVerdict::kNotLifted);
  CHECK(f.check_at(0.1, 2.0 * kLift_m * f.up_R) == GraspVerdict::kNotLifted);
  // Moved aside meanwhile (the assistant), even if it also rose.
  CHECK(f.check_at(0.1, kLift_m * f.up_R + 0.005 * side) == GraspVerdict::kNotLifted);
}

TEST_CASE("grasp verifier: one marker moved aside contradicts the others",
          "[control][grasp_verify]") {
  VerifierFixture f;
  const PerceptionOutput at_closure = f.frame(f.lifted_at - from_seconds(1.0), Vector3::Zero());
  f.verifier.arm(&at_closure, f.X_RN);
  const Timestamp now = f.lifted_at + from_seconds(0.1);
  PerceptionOutput p = f.frame(now, kLift_m * f.up_R);
  p.markers_E[index_of(MarkerId::kTail)].p_E += f.X_RE.linear().transpose() * Vector3(0.01, 0, 0);
  CHECK(f.verifier.check(now, &p, f.lifted_at) == GraspVerdict::kNotLifted);
}

TEST_CASE("grasp verifier: a marker hidden at the closure is compared with the plan's needle",
          "[control][grasp_verify]") {
  VerifierFixture f;
  // Nothing seen at the closure: every marker falls back to the plan's needle pose.
  const PerceptionOutput hidden =
      f.frame(f.lifted_at - from_seconds(1.0), Vector3(0.0, 0.02, 0.0), false);
  f.verifier.arm(&hidden, f.X_RN);
  CHECK(f.check_at(0.1, kLift_m * f.up_R) == GraspVerdict::kLifted);
  f.verifier.arm(nullptr, f.X_RN);
  CHECK(f.check_at(0.1, kLift_m * f.up_R) == GraspVerdict::kLifted);
  CHECK(f.check_at(0.1, Vector3::Zero()) == GraspVerdict::kNotLifted);
}

TEST_CASE("grasp verifier: without a current view it waits, then reports no view",
          "[control][grasp_verify]") {
  VerifierFixture f;
  f.verifier.arm(nullptr, f.X_RN);
  const Timestamp soon = f.lifted_at + from_seconds(0.5);
  const Timestamp late = f.lifted_at + from_seconds(GraspVerifier::kNoViewTimeout_s + 0.1);
  CHECK(f.verifier.check(soon, nullptr, f.lifted_at) == GraspVerdict::kWaiting);
  CHECK(f.verifier.check(late, nullptr, f.lifted_at) == GraspVerdict::kNoView);
  // A frame captured before the lift ended, or too old, does not count.
  const PerceptionOutput before = f.frame(f.lifted_at - from_seconds(0.01), kLift_m * f.up_R);
  CHECK(f.verifier.check(soon, &before, f.lifted_at) == GraspVerdict::kWaiting);
  const PerceptionOutput old = f.frame(soon - from_seconds(kMaxAge_s + 0.05), kLift_m * f.up_R);
  CHECK(f.verifier.check(soon, &old, f.lifted_at) == GraspVerdict::kWaiting);
  CHECK(grasp_verdict_name(GraspVerdict::kNoView) == "no_view");
}

TEST_CASE("grasp verifier: with no lift there is nothing to check", "[control][grasp_verify]") {
  VerifierFixture f;
  const GraspVerifier no_lift(f.needle, f.X_RE, f.up_R, 0.0, kMaxAge_s);
  const Timestamp late = f.lifted_at + from_seconds(GraspVerifier::kNoViewTimeout_s + 0.1);
  CHECK(no_lift.check(f.lifted_at, nullptr, f.lifted_at) == GraspVerdict::kWaiting);
  CHECK(no_lift.check(late, nullptr, f.lifted_at) == GraspVerdict::kLifted);
}
