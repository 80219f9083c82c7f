#include "firmware_sim/world/grasp_model.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "scene_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using testing::square_grasp_X_TN;

namespace {

constexpr double kOpen = 0.6;  // rad, a typical opening before a grasp

// Independent brute force of the gap between the closed jaws and the wire: a grid over the jaw
// rectangle against samples of the arc.
double brute_force_gap(const Needle& needle, const JawConfig& jaw, const Pose& X_TN) {
  double best = std::numeric_limits<double>::infinity();
  std::vector<Vector3> rect;
  for (int i = 0; i <= 25; ++i) {
    for (int k = 0; k <= 100; ++k) {
      rect.emplace_back(jaw.width_m * (i / 25.0 - 0.5), 0.0, -jaw.length_m * k / 100.0);
    }
  }
  for (int j = 0; j <= 1000; ++j) {
    const Vector3 p = X_TN * needle.point(needle.arc_length() * j / 1000.0);
    for (const Vector3& q : rect) best = std::min(best, (p - q).norm());
  }
  return std::max(0.0, best - needle.wire_radius());
}

}  // namespace

TEST_CASE("Wire held square between the jaws is grasped at the right arc position",
          "[firmware_sim][grasp][property]") {
  const Needle needle;
  const JawConfig jaw;
  const double u = GENERATE(0.1, 0.33, 0.5, 2.0 / 3.0, 0.9);
  const double depth = GENERATE(0.001, 0.003, 0.008);
  const double s0 = u * needle.arc_length();
  const GraspReport r =
      evaluate_jaw_closure(needle, jaw, square_grasp_X_TN(needle, s0, depth), kOpen);
  REQUIRE(r.grasped);
  CHECK(r.arc_length_m == Approx(s0).margin(1e-9));
  CHECK(r.arc_fraction == Approx(u).margin(1e-7));
  CHECK(r.p_T_grasp.isApprox(Vector3(0.0, 0.0, -depth), 1e-9));
  CHECK(r.centre_line_distance_m < 1e-9);
  CHECK(r.normal_to_jaw_axis_rad == Approx(0.0).margin(1e-9));
  CHECK(r.tangent_to_jaw_axis_rad == Approx(std::numbers::pi / 2));
  CHECK(r.n_T_needle.isApprox(Vector3::UnitZ(), 1e-12));
  // The wire crosses the jaw width: the held stretch is the chord over the width.
  CHECK(
      r.held_length_m ==
      Approx(2.0 * needle.radius() * std::asin(0.5 * jaw.width_m / needle.radius())).epsilon(1e-6));
  CHECK(r.miss_distance_m == 0.0);
}

TEST_CASE("Needle plane tilted about the wire: grasped with the tilt as the plane angle",
          "[firmware_sim][grasp]") {
  const Needle needle;
  const JawConfig jaw;
  const double tilt = GENERATE(0.2, 0.6, 1.2, -0.9);
  const double s0 = 0.6 * needle.arc_length();
  const GraspReport r =
      evaluate_jaw_closure(needle, jaw, square_grasp_X_TN(needle, s0, 0.004, tilt), kOpen);
  REQUIRE(r.grasped);
  CHECK(r.arc_length_m == Approx(s0).margin(1e-8));
  CHECK(r.normal_to_jaw_axis_rad == Approx(std::abs(tilt)).margin(1e-9));
  CHECK(r.tangent_to_jaw_axis_rad == Approx(std::numbers::pi / 2));
}

TEST_CASE("Wire along the jaws: grasped mid-jaw, tangent along the jaw axis",
          "[firmware_sim][grasp]") {
  const Needle needle;
  const JawConfig jaw;
  const double s0 = 0.5 * needle.arc_length();
  // Frenet frame A at s0 with its tangent along z_T and its inward normal along x_T: the needle
  // lies in the closing plane and curves out of the jaw width about 4.6 mm either side.
  Pose X_TA = Pose::Identity();
  X_TA.linear().col(0) = Vector3::UnitZ();
  X_TA.linear().col(1) = Vector3::UnitX();
  X_TA.linear().col(2) = Vector3::UnitY();
  X_TA.translation() = Vector3(0.0, 0.0, -0.5 * jaw.length_m);
  const Pose X_TN = X_TA * needle.frenet_frame(s0).inverse();
  const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, kOpen);
  REQUIRE(r.grasped);
  CHECK(r.arc_length_m == Approx(s0).margin(1e-5));
  CHECK(r.tangent_to_jaw_axis_rad == Approx(0.0).margin(1e-6));
  // Near the hinge the faces' wedge is narrower than the wire: that end is pushed out.
  CHECK(r.held_length_m > 0.75 * jaw.length_m);
}

TEST_CASE("Jaws closing 1 mm beyond or beside the wire miss it by 1 mm", "[firmware_sim][grasp]") {
  const Needle needle;
  const JawConfig jaw;
  const double r_wire = needle.wire_radius();
  const double s0 = 0.6 * needle.arc_length();

  SECTION("beyond the tip") {
    // The wire crosses square, 1 mm (surface to jaw tip) in front of the closed jaws.
    const Pose X_TN = square_grasp_X_TN(needle, s0, -(0.001 + r_wire));
    const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, kOpen);
    CHECK_FALSE(r.grasped);
    CHECK(r.miss_distance_m == Approx(0.001).margin(1e-7));
    CHECK(r.tip_distance_m == Approx(0.001).margin(1e-9));
    CHECK(r.nearest_arc_length_m == Approx(s0).margin(1e-5));
    CHECK(r.miss_distance_m == Approx(brute_force_gap(needle, jaw, X_TN)).margin(2e-5));
  }
  SECTION("beside the jaws") {
    // The wire runs along the jaws, its surface 1 mm outside the jaw width, curving away.
    // Tangent along z_T, inward normal along +x_T (the centre further out), normal along y_T.
    Pose X_TA = Pose::Identity();
    X_TA.linear().col(0) = Vector3::UnitZ();
    X_TA.linear().col(1) = Vector3::UnitX();
    X_TA.linear().col(2) = Vector3::UnitZ().cross(Vector3::UnitX());
    X_TA.translation() = Vector3(0.5 * jaw.width_m + 0.001 + r_wire, 0.0, -0.5 * jaw.length_m);
    const Pose X_TN = X_TA * needle.frenet_frame(s0).inverse();
    const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, kOpen);
    CHECK_FALSE(r.grasped);
    CHECK(r.miss_distance_m == Approx(0.001).margin(1e-7));
    CHECK(r.nearest_arc_length_m == Approx(s0).margin(1e-5));
  }
}

TEST_CASE("Jaws closing far from the needle miss it by the distance", "[firmware_sim][grasp]") {
  const Needle needle;
  const JawConfig jaw;
  const Pose X_TN = square_grasp_X_TN(needle, 0.013, -0.030);
  const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, kOpen);
  CHECK_FALSE(r.grasped);
  CHECK(r.miss_distance_m == Approx(0.030 - needle.wire_radius()).margin(1e-6));
  CHECK(r.miss_distance_m == Approx(brute_force_gap(needle, jaw, X_TN)).margin(2e-5));
}

TEST_CASE("The opening decides whether off-centre wire is swept in", "[firmware_sim][grasp]") {
  const Needle needle;
  const JawConfig jaw;
  JawConfig ideal = jaw;
  ideal.contact_model = false;
  const double s0 = 0.5 * needle.arc_length();
  // Square crossing 5 mm from the hinge, displaced 1.5 mm in the opening direction.
  Pose X_TN = square_grasp_X_TN(needle, s0, 0.005);
  X_TN.pretranslate(Vector3(0.0, 0.0015, 0.0));
  // Open 0.6 rad: the fingers are 5 mm * tan(0.3) = 1.55 mm apart from the centre there.
  const GraspReport wide_ideal = evaluate_jaw_closure(needle, ideal, X_TN, 0.6);
  CHECK(wide_ideal.grasped);
  CHECK(wide_ideal.centre_line_distance_m == Approx(0.0015).margin(1e-4));
  // The contact model drags the free needle into the closing plane: the wire overlapping the
  // upper finger's face is pushed clear of it, then the finger carries it about the hinge
  // (nothing resists, so nothing makes it slide), and it seats at that hinge distance.
  const GraspReport wide = evaluate_jaw_closure(needle, jaw, X_TN, 0.6);
  REQUIRE(wide.grasped);
  CHECK(wide.centre_line_distance_m < 1e-6);
  const double along_face = 0.0015 * std::sin(0.3) + 0.005 * std::cos(0.3);
  CHECK(wide.p_T_grasp.z() + jaw.length_m ==
        Approx(std::hypot(along_face, needle.wire_radius())).margin(2e-6));
  CHECK(wide.seat_displacement_m > 0.0015);
  // Barely open, 0.2 rad: 0.5 mm, the wire is outside the fingers.
  for (const JawConfig& j : {jaw, ideal}) {
    const GraspReport narrow = evaluate_jaw_closure(needle, j, X_TN, 0.2);
    CHECK_FALSE(narrow.grasped);
    CHECK(narrow.miss_distance_m == Approx(0.0015 - needle.wire_radius()).margin(1e-4));
  }

  // Ideal capture: a centreline 0.2 mm outside the fingers' reach still has its surface inside
  // it (wire radius 0.35 mm) and is held; 0.4 mm outside it slips out.
  Pose X_TN_edge = square_grasp_X_TN(needle, s0, 0.005);
  X_TN_edge.pretranslate(Vector3(0.0, 0.005 * std::tan(0.1) + 0.0002, 0.0));
  CHECK(evaluate_jaw_closure(needle, ideal, X_TN_edge, 0.2).grasped);
  // Contact: a centreline outside the finger's face is pushed away by it, not in.
  CHECK_FALSE(evaluate_jaw_closure(needle, jaw, X_TN_edge, 0.2).grasped);
  X_TN_edge.pretranslate(Vector3(0.0, 0.0002, 0.0));  // now 0.4 mm outside: slips out
  CHECK_FALSE(evaluate_jaw_closure(needle, ideal, X_TN_edge, 0.2).grasped);
  // A centreline just inside the face, its surface overlapping the finger, is swept in.
  Pose X_TN_inside = square_grasp_X_TN(needle, s0, 0.005);
  X_TN_inside.pretranslate(Vector3(0.0, 0.005 * std::tan(0.1) - 0.0002, 0.0));
  CHECK(evaluate_jaw_closure(needle, jaw, X_TN_inside, 0.2).grasped);
}

TEST_CASE("Closure measurements agree with brute force on random poses",
          "[firmware_sim][grasp][property]") {
  const Needle needle;
  JawConfig jaw;
  jaw.contact_model = false;  // the measurements of the pose as it is
  std::mt19937_64 rng(GENERATE(range(1, 16)));
  // Random needle poses with the needle somewhere near the jaws.
  Pose X_TN = testing::random_pose(rng, 0.012);
  X_TN.translation().z() -= 0.005;
  const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, kOpen);
  const double brute = brute_force_gap(needle, jaw, X_TN);
  CHECK(r.miss_distance_m <= brute + 1e-9);
  CHECK(r.miss_distance_m >= brute - 2e-4);  // grid spacing
  if (r.grasped) {
    // The grasp point is on the wire and inside the capture wedge.
    const Vector3 p = r.p_T_grasp;
    CHECK(std::abs(p.x()) <= 0.5 * jaw.width_m + 1e-12);
    CHECK(p.z() <= 1e-12);
    CHECK(p.z() >= -jaw.length_m - 1e-12);
    CHECK(std::abs(p.y()) <=
          (p.z() + jaw.length_m) * std::tan(0.5 * kOpen) + needle.wire_radius() + 1e-9);
    CHECK((X_TN * needle.point(r.arc_length_m) - p).norm() < 1e-12);
    CHECK(r.X_TN_seated.isApprox(X_TN, 1e-15));
  }
}

TEST_CASE("Grasp model: close on the wire attaches, the needle follows, opening releases",
          "[firmware_sim][grasp]") {
  const Needle needle;
  GraspModel model(needle, JawConfig{});
  std::mt19937_64 rng(4);
  const Pose X_WN = testing::random_pose(rng, 0.05);
  const double s0 = 0.62 * needle.arc_length();
  const Pose X_TN = square_grasp_X_TN(needle, s0, 0.003);
  const Pose X_WT = X_WN * X_TN.inverse();
  Timestamp t{0};
  const auto tick = [&](const Pose& jaw_pose, double angle, const Pose& needle_pose) {
    t += std::chrono::milliseconds(10);
    return model.update(t, jaw_pose, angle, needle_pose);
  };

  CHECK_FALSE(tick(X_WT, 0.0, X_WN));  // starts closed: nothing to close
  CHECK_FALSE(model.jaws_open());
  CHECK_FALSE(tick(X_WT, 0.1, X_WN));  // within the hysteresis band: still closed
  CHECK_FALSE(tick(X_WT, 0.7, X_WN));
  CHECK(model.jaws_open());
  CHECK_FALSE(tick(X_WT, 0.3, X_WN));  // closing, not yet closed
  const auto grasp = tick(X_WT, 0.0, X_WN);
  REQUIRE(grasp);
  CHECK(grasp->type == GraspEventType::kGrasped);
  CHECK(grasp->report.arc_length_m == Approx(s0).margin(1e-9));
  CHECK(grasp->report.opening_rad == Approx(0.7));
  CHECK(grasp->report.stamp == t);
  CHECK(model.holds_needle());
  // Square in the closing plane: seated where it was.
  CHECK(model.X_TN().isApprox(X_TN, 1e-12));
  CHECK(grasp->report.seat_displacement_m < 1e-12);

  // The jaws move away: the needle goes with them, rigidly.
  Pose X_WT_moved = X_WT;
  X_WT_moved.pretranslate(Vector3(0.01, -0.02, 0.03));
  X_WT_moved.rotate(Eigen::AngleAxisd(0.4, Vector3::UnitY()));
  CHECK_FALSE(tick(X_WT_moved, 0.02, X_WT_moved * model.X_TN()));
  CHECK((X_WT_moved * model.X_TN()).isApprox(X_WT_moved * X_TN, 1e-12));
  CHECK_FALSE(tick(X_WT_moved, 0.12, X_WT_moved * model.X_TN()));  // below open_above
  CHECK(model.holds_needle());

  const auto release = tick(X_WT_moved, 0.5, X_WT_moved * model.X_TN());
  REQUIRE(release);
  CHECK(release->type == GraspEventType::kReleased);
  CHECK(release->report.stamp == t);
  CHECK_FALSE(model.holds_needle());

  // Closing again with the needle left behind 5 cm away: a miss.
  Pose X_WT_far = X_WT_moved;
  X_WT_far.pretranslate(Vector3(0.0, 0.0, 0.05));
  const auto miss = tick(X_WT_far, -0.1, X_WT_moved * X_TN);
  REQUIRE(miss);
  CHECK(miss->type == GraspEventType::kMissed);
  CHECK(miss->report.miss_distance_m > 0.04);
  CHECK_FALSE(model.holds_needle());
  REQUIRE(model.last_closure());
  CHECK_FALSE(model.last_closure()->grasped);
}

TEST_CASE("Grasp model ignores non-finite input", "[firmware_sim][grasp]") {
  const Needle needle;
  GraspModel model(needle, JawConfig{});
  const Pose X_TN = square_grasp_X_TN(needle, 0.013, 0.003);
  CHECK_FALSE(model.update(Timestamp{1}, X_TN.inverse(), 0.8, Pose::Identity()));
  CHECK_FALSE(model.update(Timestamp{2}, X_TN.inverse(), std::nan(""), Pose::Identity()));
  CHECK(model.jaws_open());
  Pose bad = X_TN.inverse();
  bad.translation().x() = std::numeric_limits<double>::infinity();
  CHECK_FALSE(model.update(Timestamp{3}, bad, 0.0, Pose::Identity()));
  CHECK(model.jaws_open());
  const auto e = model.update(Timestamp{4}, X_TN.inverse(), 0.0, Pose::Identity());
  REQUIRE(e);
  CHECK(e->type == GraspEventType::kGrasped);
}

TEST_CASE("Invalid jaw configs are rejected", "[firmware_sim][grasp]") {
  JawConfig c;
  c.open_above_rad = c.closed_below_rad;
  CHECK_THROWS_AS(GraspModel(Needle{}, c), std::invalid_argument);
  c = {};
  c.width_m = 0.0;
  CHECK_THROWS_AS(GraspModel(Needle{}, c), std::invalid_argument);
}
