#include "firmware_sim/world/scene.h"

#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <numbers>

#include "kinematics/psm_kinematics_config.h"
#include "scene_test_support.h"
#include "support/shipped_config.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using namespace std::chrono_literals;

namespace {

SceneConfig still_scene() {
  SceneConfig c;
  c.assistant.script = MotionScript::kHold;
  c.assistant.tremor.enabled = false;
  return c;
}

// Instrument state with the jaw tip at X_WT (in W) for `scene`.
InstrumentState jaws_at(const Scene& scene, const Pose& X_WT, double jaw_angle) {
  InstrumentState s;
  s.X_RT = scene.X_RW() * X_WT;
  s.p_R_wrist = s.X_RT * Vector3(0.0, 0.0, -0.0102);
  s.jaw_angle_rad = jaw_angle;
  return s;
}

}  // namespace

TEST_CASE("Scene frames are consistent", "[firmware_sim][scene]") {
  Scene scene(SceneConfig{}, 1);
  scene.step(Timestamp{0});
  const auto p_W = scene.marker_centres_W();
  const auto p_R = scene.marker_centres_R();
  const auto p_E = scene.marker_centres_E();
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    CHECK((scene.X_RW() * p_W[i] - p_R[i]).norm() < 1e-15);
    CHECK((scene.X_WE() * p_E[i] - p_W[i]).norm() < 1e-15);
    CHECK(p_E[i].z() > 0.06);  // in front of the camera, about 80 mm away
    CHECK(p_E[i].z() < 0.10);
    // Close to the optical axis: well inside a 60-degree field of view.
    CHECK(p_E[i].head<2>().norm() < 0.3 * p_E[i].z());
  }
  CHECK(scene.X_RN().isApprox(scene.X_RW() * scene.X_WN(), 1e-15));
  CHECK(scene.X_EN().isApprox(scene.X_WE().inverse() * scene.X_WN(), 1e-15));
  CHECK((scene.X_WF().translation() - scene.X_WE().translation()).norm() == Approx(0.0055));
  CHECK((scene.X_WE().inverse() * scene.X_WF().translation()).isApprox(Vector3(0.0055, 0, 0)));
  CHECK(scene.X_RE().isApprox(scene.X_RW() * scene.X_WE(), 1e-15));
  // The needle faces the camera and sits about 150 mm below the RCM.
  CHECK(scene.X_EN().linear().col(2).z() < -0.99);
  CHECK(scene.X_RN().translation().z() == Approx(-0.150).margin(0.002));
  // Needle, markers and grasper are clear of the boards.
  for (double u = 0.0; u <= 1.0; u += 0.05) {
    CHECK(scene.workspace().clearance(scene.X_WN() * scene.needle().point(u * 0.026)) > 0.005);
  }
  CHECK(scene.workspace().clearance(scene.X_WG().translation()) > 0.005);
  const auto planes_R = scene.planes_R();
  REQUIRE(planes_R.size() == 3);
  for (std::size_t i = 0; i < planes_R.size(); ++i) {
    CHECK(planes_R[i].normal().isApprox(scene.X_RW().linear() * scene.planes_W()[i].normal()));
    CHECK(planes_R[i].signed_distance(p_R[1]) ==
          Approx(scene.planes_W()[i].signed_distance(p_W[1])).margin(1e-12));
  }
}

TEST_CASE("The default needle is reachable by the PSM from above",
          "[firmware_sim][scene][kinematics]") {
  const PsmModel model(load_psm_kinematics(default_psm_kinematics_path(shipped_config_dir())));
  Scene scene(SceneConfig{}, 1);
  // Jaw tip at the middle marker, pointing down along -z_W (the paper's approach direction),
  // and 25 mm above it (the follow offset).
  for (double offset : {0.0, 0.025}) {
    Pose X_WT = Pose::Identity();
    X_WT.linear() = Eigen::AngleAxisd(std::numbers::pi, Vector3::UnitX()).toRotationMatrix();
    X_WT.translation() = scene.marker_centres_W()[1] + Vector3(0.0, 0.0, offset);
    const Pose X_RT = scene.X_RW() * X_WT;
    Pose X_RK = X_RT;
    X_RK.translate(Vector3(0.0, 0.0, -model.config().jaw_tip_offset_m));
    JointPositions seed{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};
    const Result<IkSolution> ik = model.inverse(X_RK, seed);
    REQUIRE(ik.is_ok());
    CHECK(ik->joints[kInsertionJoint] > 0.10);
    CHECK(ik->joints[kInsertionJoint] < 0.17);
    CHECK(model.check_limits(ik->joints).is_ok());
    // instrument_state() reproduces the tool tip and puts the wrist on the shaft line.
    const InstrumentState s = instrument_state(model, ik->joints, 0.3);
    CHECK(s.X_RT.isApprox(X_RT, 1e-6));
    CHECK(s.jaw_angle_rad == 0.3);
    const Vector3 shaft = s.p_R_wrist.normalized();
    const Vector3 shaft_axis = model.frames(ik->joints)[3].linear().col(2);  // roll axis
    CHECK(std::abs(shaft.dot(shaft_axis)) == Approx(1.0).margin(1e-9));
    CHECK((s.X_RT.translation() - s.p_R_wrist).norm() < 0.025);
    // The jaw frame convention of grasp_model.h: the hinge (wrist-yaw axis, DH z_6) is x_T and
    // T lies on z_K ahead of K.
    const auto frames = model.frames(ik->joints);
    CHECK(std::abs(s.X_RT.linear().col(0).dot(frames[5].linear().col(2))) ==
          Approx(1.0).margin(1e-12));
    CHECK((s.X_RT.translation() - frames[6].translation())
              .isApprox(model.config().jaw_tip_offset_m * frames[6].linear().col(2), 1e-12));
  }
}

TEST_CASE("Scene runs are deterministic per seed", "[firmware_sim][scene][property]") {
  const std::uint64_t seed = GENERATE(1ULL, 42ULL, 1000ULL);
  Scene a(SceneConfig{}, seed);
  Scene b(SceneConfig{}, seed);
  Scene c(SceneConfig{}, seed + 1);
  bool differs = false;
  for (int i = 0; i < 500; ++i) {
    const Timestamp t = i * 40ms;
    a.step(t);
    b.step(t);
    c.step(t);
    const SceneSnapshot sa = a.snapshot();
    const SceneSnapshot sb = b.snapshot();
    REQUIRE(sa.X_WN.isApprox(sb.X_WN, 0.0));
    REQUIRE(sa.needle_still == sb.needle_still);
    REQUIRE(sa.p_E_markers[1] == sb.p_E_markers[1]);
    differs = differs || !sa.X_WN.isApprox(c.snapshot().X_WN, 1e-9);
    CHECK(sa.stamp == t);
  }
  CHECK(differs);
}

TEST_CASE("Stillness ground truth follows the assistant's script", "[firmware_sim][scene]") {
  SceneConfig config;
  config.assistant.waypoints.initial_hold_s = 1.0;
  Scene scene(config, 3);
  scene.step(500ms);
  CHECK(scene.needle_still());  // initial hold, tremor on
  CHECK(scene.snapshot().needle_still);
  scene.step(1500ms);
  CHECK_FALSE(scene.needle_still());  // first transition (at least 0.5 s long)
  CHECK(scene.v_W_needle().norm() > 1e-4);
}

TEST_CASE("Hand-off: the PSM grasps the needle, carries it and lets it go",
          "[firmware_sim][scene]") {
  Scene scene(still_scene(), 1);
  scene.step(0ms);
  const Pose X_WN0 = scene.X_WN();
  const Pose X_WG0 = scene.X_WG();
  const double s_plan = 2.0 / 3.0 * scene.needle().arc_length();
  const Pose X_WT = X_WN0 * testing::square_grasp_X_TN(scene.needle(), s_plan, 0.003).inverse();

  scene.set_instrument(jaws_at(scene, X_WT, 0.0));
  CHECK_FALSE(scene.step(10ms));
  scene.set_instrument(jaws_at(scene, X_WT, 0.8));
  CHECK_FALSE(scene.step(20ms));
  scene.set_instrument(jaws_at(scene, X_WT, 0.0));
  const auto grasp = scene.step(30ms);
  REQUIRE(grasp);
  CHECK(grasp->type == GraspEventType::kGrasped);
  CHECK(grasp->report.arc_length_m == Approx(s_plan).margin(1e-9));
  CHECK(grasp->report.X_WT.isApprox(X_WT, 1e-12));
  CHECK(scene.holder() == NeedleHolder::kInstrument);
  CHECK_FALSE(scene.assistant_holds_needle());
  CHECK(scene.X_WN().isApprox(X_WN0, 1e-12));  // no jump at the hand-off
  REQUIRE(scene.grasp_events().size() == 1);

  // Lift the needle 10 mm: it follows the jaws; the assistant's grasper stays where it let go.
  Pose X_WT_up = X_WT;
  X_WT_up.pretranslate(Vector3(0.0, 0.0, 0.010));
  scene.set_instrument(jaws_at(scene, X_WT_up, 0.0));
  CHECK_FALSE(scene.step(40ms));
  CHECK((scene.X_WN().translation() - X_WN0.translation()).isApprox(Vector3(0, 0, 0.010), 1e-9));
  CHECK(scene.X_WN().linear().isApprox(X_WN0.linear(), 1e-12));
  CHECK(scene.X_WG().isApprox(X_WG0, 1e-15));
  CHECK(scene.v_W_needle().z() == Approx(1.0));  // 10 mm in 10 ms
  CHECK_FALSE(scene.needle_still());
  CHECK(scene.snapshot().holder == NeedleHolder::kInstrument);
  CHECK(scene.snapshot().X_WT.isApprox(X_WT_up, 1e-12));

  scene.set_instrument(jaws_at(scene, X_WT_up, 0.6));
  const auto release = scene.step(50ms);
  REQUIRE(release);
  CHECK(release->type == GraspEventType::kReleased);
  CHECK(scene.holder() == NeedleHolder::kNone);
  const Pose X_WN_dropped = scene.X_WN();
  Pose X_WT_away = X_WT_up;
  X_WT_away.pretranslate(Vector3(0.0, 0.0, 0.02));
  scene.set_instrument(jaws_at(scene, X_WT_away, 0.6));
  scene.step(60ms);
  CHECK(scene.X_WN().isApprox(X_WN_dropped, 0.0));  // it stays where it was let go
  scene.step(70ms);
  CHECK(scene.needle_still());
  CHECK(needle_holder_slug(scene.holder()) == "none");
}

TEST_CASE("Without hand-off the assistant keeps the needle", "[firmware_sim][scene]") {
  SceneConfig config = still_scene();
  config.grasper.releases_on_psm_grasp = false;
  Scene scene(config, 1);
  scene.step(0ms);
  const Pose X_WN0 = scene.X_WN();
  const Pose X_WT = X_WN0 * testing::square_grasp_X_TN(scene.needle(), 0.017, 0.003).inverse();
  scene.set_instrument(jaws_at(scene, X_WT, 0.8));
  scene.step(10ms);
  scene.set_instrument(jaws_at(scene, X_WT, 0.0));
  const auto grasp = scene.step(20ms);
  REQUIRE(grasp);
  CHECK(grasp->type == GraspEventType::kGrasped);
  CHECK(scene.holder() == NeedleHolder::kAssistant);
  Pose X_WT_up = X_WT;
  X_WT_up.pretranslate(Vector3(0.0, 0.0, 0.010));
  scene.set_instrument(jaws_at(scene, X_WT_up, 0.0));
  scene.step(30ms);
  CHECK(scene.X_WN().isApprox(X_WN0, 1e-15));
}

TEST_CASE("Closing beside the needle is a miss and leaves it with the assistant",
          "[firmware_sim][scene]") {
  Scene scene(still_scene(), 1);
  scene.step(0ms);
  const double r_wire = scene.needle().wire_radius();
  // Jaws square to the wire but stopping 1 mm short of it.
  const Pose X_WT =
      scene.X_WN() * testing::square_grasp_X_TN(scene.needle(), 0.017, -(0.001 + r_wire)).inverse();
  scene.set_instrument(jaws_at(scene, X_WT, 0.8));
  scene.step(10ms);
  scene.set_instrument(jaws_at(scene, X_WT, 0.0));
  const auto miss = scene.step(20ms);
  REQUIRE(miss);
  CHECK(miss->type == GraspEventType::kMissed);
  CHECK(miss->report.miss_distance_m == Approx(0.001).margin(1e-6));
  CHECK(scene.holder() == NeedleHolder::kAssistant);
}

TEST_CASE("The assistant's grasper holds the needle between its jaws", "[firmware_sim][scene]") {
  Scene scene(SceneConfig{}, 1);
  const AssistantGrasperConfig& g = scene.config().grasper;
  const double s_hold = g.hold_fraction * scene.needle().arc_length();
  const Vector3 p_G = scene.X_GN() * scene.needle().point(s_hold);
  CHECK(p_G.isApprox(Vector3(0.0, 0.0, -0.5 * g.jaw_length_m), 1e-12));
  // The wire runs across the grasper jaws (along x_G).
  const Vector3 t_G = scene.X_GN().linear() * scene.needle().tangent(s_hold);
  CHECK(std::abs(t_G.x()) == Approx(1.0));
  // The shaft comes from the camera's side of the needle plane.
  const Vector3 shaft_back_N = scene.X_GN().inverse().linear() * -Vector3::UnitZ();
  CHECK(shaft_back_N.z() > 0.5);
  // Its pose in W follows the needle.
  for (int i = 0; i < 50; ++i) {
    scene.step(i * 100ms);
    CHECK(scene.X_WG().isApprox(scene.X_WN() * scene.X_GN().inverse(), 1e-12));
  }
}

TEST_CASE("A time earlier than the last step is ignored", "[firmware_sim][scene]") {
  Scene scene(SceneConfig{}, 9);
  scene.step(2000ms);
  const Pose X = scene.X_WN();
  CHECK_FALSE(scene.step(1000ms));
  CHECK(scene.now() == Timestamp{2000ms});
  CHECK(scene.X_WN().isApprox(X, 0.0));
}

TEST_CASE("Hand-off with the contact model: the needle is held where the jaws seated it",
          "[firmware_sim][scene][contact]") {
  Scene scene(still_scene(), 1);
  scene.step(0ms);
  const Pose X_WN0 = scene.X_WN();
  const double s_plan = 2.0 / 3.0 * scene.needle().arc_length();
  // The jaws close 0.8 mm off the wire, across the closing plane.
  Pose X_TN = testing::square_grasp_X_TN(scene.needle(), s_plan, 0.004);
  X_TN.pretranslate(Vector3(0.0, 0.0008, 0.0));
  const Pose X_WT = X_WN0 * X_TN.inverse();
  scene.set_instrument(jaws_at(scene, X_WT, 0.9));
  CHECK_FALSE(scene.step(10ms));
  CHECK(scene.X_WN().isApprox(X_WN0, 1e-12));  // open jaws around the wire touch nothing
  scene.set_instrument(jaws_at(scene, X_WT, 0.0));
  const auto grasp = scene.step(20ms);
  REQUIRE(grasp);
  REQUIRE(grasp->type == GraspEventType::kGrasped);
  CHECK(scene.holder() == NeedleHolder::kInstrument);
  CHECK(scene.X_WN().isApprox(X_WT * grasp->report.X_TN_seated, 1e-12));
  CHECK(grasp->report.seat_displacement_m > 0.0007);
  CHECK(std::abs(grasp->report.p_T_grasp.y()) < scene.needle().wire_radius());
  const Pose X_TN_held = X_WT.inverse() * scene.X_WN();
  CHECK(finger_penetration(scene.needle(), scene.config().instrument.jaw,
                           grasp->report.clamped_jaw_angle_rad, X_TN_held) < 1e-9);

  SECTION("the ideal model holds it where it was") {
    Scene ideal(make_ideal(still_scene()), 1);
    ideal.step(0ms);
    ideal.set_instrument(jaws_at(ideal, X_WT, 0.9));
    ideal.step(10ms);
    ideal.set_instrument(jaws_at(ideal, X_WT, 0.0));
    REQUIRE(ideal.step(20ms));
    CHECK(ideal.X_WN().isApprox(X_WN0, 1e-12));
  }
}
