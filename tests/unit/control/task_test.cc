// Grasp planner, task state machine and task config.
#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <tuple>

#include "control/grasp_planner.h"
#include "control/task_config.h"
#include "control/task_controller.h"
#include "control_test_support.h"
#include "core/config.h"
#include "support/shipped_config.h"

using namespace needlepick;
using namespace needlepick::control;
using namespace needlepick::control::testing;

namespace {

const JointPositions kStart{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};

/// Workspace and camera as in config/sim/scene.json (RCM above the boards, camera looking at
/// the workspace centre from above one corner).
Pose scene_X_RW() {
  Pose X = Pose::Identity();
  X.linear() = Eigen::AngleAxisd(30.0 * M_PI / 180.0, Vector3::UnitZ()).toRotationMatrix();
  X.translation() = Vector3(-0.0233, -0.0633, -0.185);
  return X;
}
Pose scene_X_WE() {
  const Vector3 eye(0.0992, 0.0992, 0.0744), at(0.05, 0.05, 0.035);
  const Vector3 z = (at - eye).normalized();
  const Vector3 x = z.cross(Vector3::UnitZ()).normalized();  // image x to the right
  const Vector3 y = z.cross(x);
  Pose X = Pose::Identity();
  X.linear().col(0) = x;
  X.linear().col(1) = y;
  X.linear().col(2) = z;
  X.translation() = eye;
  return X;
}
/// A needle at p_W facing the camera (z_N towards it), arc bowing up.
Pose needle_X_WN(const Vector3& p_W) {
  const Vector3 z = (scene_X_WE().translation() - p_W).normalized();
  const Vector3 x = (Vector3::UnitZ() - Vector3::UnitZ().dot(z) * z).normalized();
  Pose X = Pose::Identity();
  X.linear().col(0) = x;
  X.linear().col(1) = z.cross(x);
  X.linear().col(2) = z;
  X.translation() = p_W;
  return X;
}

PerceptionOutput tracked_needle(const Pose& X_EN, Timestamp stamp) {
  PerceptionOutput p;
  p.capture_stamp = stamp;
  p.output_stamp = stamp;
  p.needle.state = NeedleTrackState::kTracked;
  p.needle.X_EN = X_EN;
  p.needle.stamp = stamp;
  return p;
}

}  // namespace

TEST_CASE("grasp planner: jaw axis through the needle plane, 2/3 from the tip, reachable",
          "[control][grasp]") {
  const NeedleModel needle;
  GraspConfig c;
  const GraspPlanner planner(psm_model(), needle, c);
  const Pose X_RW = scene_X_RW();
  for (const Vector3& p_W :
       {Vector3(0.05, 0.05, 0.035), Vector3(0.04, 0.06, 0.03), Vector3(0.06, 0.04, 0.045)}) {
    const Pose X_RN = X_RW * needle_X_WN(p_W);
    const Result<GraspPlan> plan = planner.plan(X_RN, Vector3::Zero(), kStart);
    REQUIRE(plan.is_ok());
    const GraspPlan& g = *plan;
    // FK of the planned joints is the planned pose.
    const Pose fk = psm_model().forward_tool_tip(g.q_grasp);
    CHECK((fk.translation() - g.X_RT_grasp.translation()).norm() < 1e-6);
    CHECK(rotation_angle_between(fk.linear(), g.X_RT_grasp.linear()) < 1e-6);
    const Pose fk_pre = psm_model().forward_tool_tip(g.q_pre);
    CHECK((fk_pre.translation() - g.X_RT_pre.translation()).norm() < 1e-6);
    // Pre-grasp backed off along the jaw axis.
    CHECK(
        (g.X_RT_grasp.translation() - g.X_RT_pre.translation()).dot(g.X_RT_grasp.linear().col(2)) ==
        Approx(c.pre_grasp_distance_m));
    // The wire at the grasp point sits jaw_depth inside the jaws, on their centre line.
    const Vector3 wire_T = g.X_RT_grasp.inverse() * g.p_R_grasp_point;
    CHECK(wire_T.x() == Approx(0.0).margin(1e-9));
    CHECK(wire_T.y() == Approx(0.0).margin(1e-9));
    CHECK(wire_T.z() == Approx(-c.jaw_depth_m));
    CHECK(g.arc_length_m == Approx(2.0 / 3.0 * needle.config().arc_length_m));
    // Jaw axis perpendicular to the needle plane (within the reachability search).
    const double angle =
        std::acos(std::clamp(-g.X_RT_grasp.linear().col(2).dot(X_RN.linear().col(2)), -1.0, 1.0));
    CHECK(angle <= std::hypot(g.tilt_rad, g.twist_rad) + 1e-9);
    CHECK(std::abs(g.tilt_rad) <= c.max_tilt_rad);
    // The wire tangent crosses the jaws square (x_T along it) unless tilted/twisted.
    if (g.twist_rad == 0.0) {
      const Vector3 t_R = X_RN.linear() * needle.tangent_N(c.arc_fraction_from_tip);
      CHECK(std::abs(g.X_RT_grasp.linear().col(0).dot(t_R)) == Approx(1.0).epsilon(1e-9));
    }
  }
  // Out of reach: refused with a reason, never a partial plan.
  const Pose far = X_RW * needle_X_WN(Vector3(0.05, 0.05, -0.5));
  const Result<GraspPlan> none = planner.plan(far, Vector3::Zero(), kStart);
  CHECK_FALSE(none.is_ok());
  CHECK_FALSE(none.status().message().empty());
  Pose nan = X_RW;
  nan.translation().x() = std::numeric_limits<double>::quiet_NaN();
  CHECK(planner.plan(nan, Vector3::Zero(), kStart).status().code() == StatusCode::kInvalidArgument);
}

TEST_CASE("grasp planner: with a tool correction, the joints reach the plan in Rk",
          "[control][grasp]") {
  // p_R = p_Rk + δ_R: the plan's true poses are where the tool should be, its kinematic poses
  // what the joints reach by nominal forward kinematics.
  const NeedleModel needle;
  const GraspPlanner planner(psm_model(), needle, GraspConfig{});
  const Pose X_RN = scene_X_RW() * needle_X_WN(Vector3(0.05, 0.05, 0.035));
  const Vector3 delta_R(0.002, -0.003, 0.001);
  const Result<GraspPlan> plan = planner.plan(X_RN, delta_R, kStart);
  REQUIRE(plan.is_ok());
  const GraspPlan& g = *plan;
  CHECK(g.delta_R == delta_R);
  CHECK(g.X_RN.isApprox(X_RN, 0.0));
  for (const auto& [q, X_RkT, X_RT] : {std::tuple{g.q_grasp, g.X_RkT_grasp, g.X_RT_grasp},
                                       std::tuple{g.q_pre, g.X_RkT_pre, g.X_RT_pre}}) {
    const Pose fk = psm_model().forward_tool_tip(q);
    CHECK((fk.translation() - X_RkT.translation()).norm() < 1e-6);
    CHECK(rotation_angle_between(fk.linear(), X_RkT.linear()) < 1e-6);
    CHECK((X_RT.translation() - (X_RkT.translation() + delta_R)).norm() < 1e-12);
    CHECK(X_RT.linear() == X_RkT.linear());
  }
  // The grasp point is on the true needle, and the jaws hold it there in R.
  const Vector3 wire_T = g.X_RT_grasp.inverse() * g.p_R_grasp_point;
  CHECK(wire_T.head<2>().norm() < 1e-9);
  // The same as planning, without correction, for the needle shifted into Rk.
  Pose X_RkN = X_RN;
  X_RkN.translation() -= delta_R;
  const Result<GraspPlan> in_Rk = planner.plan(X_RkN, Vector3::Zero(), kStart);
  REQUIRE(in_Rk.is_ok());
  CHECK(in_Rk->q_grasp == g.q_grasp);
  CHECK(in_Rk->X_RkT_grasp.isApprox(g.X_RkT_grasp, 0.0));
}

TEST_CASE("task: events are handed over by the call that made them, once", "[control][task]") {
  const NeedleModel needle;
  const TaskConfig config = load_task_config(default_task_config_path(shipped_config_dir()));
  const Pose X_RW = scene_X_RW();
  TaskController task(psm_model(), needle, config, X_RW * scene_X_WE(), X_RW);
  Timestamp t = from_seconds(1.0);
  const TaskCommandResult started = task.start(t);
  REQUIRE(started.status.is_ok());
  REQUIRE(started.events.size() == 1);
  CHECK(started.events[0].from == TaskState::kIdle);
  CHECK(started.events[0].to == TaskState::kFollowing);
  CHECK(started.events[0].reason == "start");
  const TaskCommandResult refused = task.start(t);
  CHECK(refused.status.code() == StatusCode::kFailedPrecondition);
  CHECK(refused.events.empty());

  const RobotState robot = ready_state(task.home_joints(), t);
  TaskInput in;
  in.robot = &robot;
  t += from_seconds(0.04);
  in.now = t;
  const TaskStepResult first = task.step(in);  // no needle: reported once
  REQUIRE(first.events.size() == 1);
  CHECK(first.events[0].reason == "needle_lost");
  CHECK(first.events[0].stamp == t);
  t += from_seconds(0.04);
  in.now = t;
  CHECK(task.step(in).events.empty());

  const TaskCommandResult aborted = task.abort(t, "operator");
  REQUIRE(aborted.events.size() == 1);
  CHECK(aborted.events[0].to == TaskState::kAborted);
  CHECK(aborted.events[0].reason == "operator");
  CHECK(task_event_text(aborted.events[0]) == "FOLLOWING -> ABORTED (operator)");
  CHECK(task.fault(t, "robot_io_error").events.empty());  // refused when aborted
  const TaskCommandResult reset = task.reset(t);
  REQUIRE(reset.events.size() == 1);
  CHECK(reset.events[0].to == TaskState::kIdle);
  CHECK(task.telemetry().state == TaskState::kIdle);
  CHECK(task.telemetry().phase == TaskPhase::kNone);
}

TEST_CASE("task states: the variant's alternatives are TaskState's, phases follow the state",
          "[control][task]") {
  CHECK(task_state_of(TaskStateData{task_states::Idle{}}) == TaskState::kIdle);
  CHECK(task_state_of(TaskStateData{task_states::Following{}}) == TaskState::kFollowing);
  CHECK(task_state_of(TaskStateData{task_states::Approaching{}}) == TaskState::kApproaching);
  CHECK(task_state_of(TaskStateData{task_states::Grasping{}}) == TaskState::kGrasping);
  CHECK(task_state_of(TaskStateData{task_states::Returning{}}) == TaskState::kReturning);
  CHECK(task_state_of(TaskStateData{task_states::Done{}}) == TaskState::kDone);
  CHECK(task_state_of(TaskStateData{task_states::Aborted{}}) == TaskState::kAborted);
  CHECK(task_state_of(TaskStateData{task_states::Fault{}}) == TaskState::kFault);
  task_states::Following following;
  CHECK(task_phase_of(following) == TaskPhase::kNone);
  following.retreating = true;
  CHECK(task_phase_of(following) == TaskPhase::kRetreat);
  task_states::Approaching approaching;
  CHECK(task_phase_of(approaching) == TaskPhase::kToPreGrasp);
  approaching.phase = TaskPhase::kFinalApproach;
  CHECK(task_phase_of(approaching) == TaskPhase::kFinalApproach);
  CHECK(task_phase_of(task_states::Grasping{}) == TaskPhase::kClose);
  CHECK(task_phase_of(task_states::Returning{}) == TaskPhase::kHome);
  CHECK(task_phase_of(task_states::Aborted{}) == TaskPhase::kNone);
}

TEST_CASE("task: transitions, abort from every state holds at the measured position",
          "[control][task]") {
  const NeedleModel needle;
  const TaskConfig config = load_task_config(default_task_config_path(shipped_config_dir()));
  const Pose X_RW = scene_X_RW();
  const Pose X_RE = X_RW * scene_X_WE();
  TaskController task(psm_model(), needle, config, X_RE, X_RW);
  CHECK(task.state() == TaskState::kIdle);
  Timestamp t = from_seconds(1.0);
  const RobotState robot = ready_state(task.home_joints(), t);
  TaskInput in;
  in.now = t;
  in.robot = &robot;
  CHECK_FALSE(task.step(in).target.has_value());  // IDLE commands nothing
  CHECK_FALSE(task.reset(t).status.is_ok() == false);

  REQUIRE(task.start(t).status.is_ok());
  CHECK(task.state() == TaskState::kFollowing);
  CHECK_FALSE(task.start(t).status.is_ok());  // already running

  SECTION("lost needle → hold (no target), reported once") {
    int lost = 0;
    for (int k = 0; k < 5; ++k) {
      t += from_seconds(0.04);
      in.now = t;
      const TaskStepResult stepped = task.step(in);
      CHECK_FALSE(stepped.target.has_value());
      for (const TaskEvent& e : stepped.events) lost += e.reason == "needle_lost" ? 1 : 0;
    }
    CHECK(lost == 1);
    CHECK(task.state() == TaskState::kFollowing);
  }
  SECTION("stale needle → hold") {
    const Pose X_EN = X_RE.inverse() * X_RW * needle_X_WN(Vector3(0.05, 0.05, 0.035));
    const PerceptionOutput old = tracked_needle(X_EN, t - from_seconds(1.0));
    in.perception = &old;
    t += from_seconds(0.04);
    in.now = t;
    CHECK_FALSE(task.step(in).target.has_value());
  }
  SECTION("fresh needle → follow it; still → approach; abort holds at measured") {
    const Pose X_EN = X_RE.inverse() * X_RW * needle_X_WN(Vector3(0.05, 0.05, 0.035));
    PerceptionOutput p;
    std::optional<JointTarget> last;
    for (int k = 0; k < 40 && task.state() == TaskState::kFollowing; ++k) {
      t += from_seconds(0.04);
      p = tracked_needle(X_EN, t);
      in.perception = &p;
      in.now = t;
      // Pretend the arm tracks the target perfectly.
      RobotState r = ready_state(last ? last->q : task.home_joints(), t);
      in.robot = &r;
      last = task.step(in).target;
      REQUIRE(last.has_value());
      REQUIRE(last->q.all_finite());
      CHECK(psm_model().check_limits(last->q).is_ok());
    }
    CHECK(task.state() == TaskState::kApproaching);
    REQUIRE(task.telemetry().plan.has_value());
    // Abort: one hold target at the measured joints, then nothing.
    const JointPositions measured{0.01, 0.02, 0.13, 0.0, 0.1, 0.0};
    RobotState r = ready_state(measured, t);
    in.robot = &r;
    REQUIRE(task.abort(t).status.is_ok());
    CHECK(task.state() == TaskState::kAborted);
    t += from_seconds(0.04);
    in.now = t;
    const std::optional<JointTarget> hold = task.step(in).target;
    REQUIRE(hold.has_value());
    CHECK(hold->q == measured);
    CHECK(hold->reach_by == hold->stamp);
    t += from_seconds(0.04);
    in.now = t;
    CHECK_FALSE(task.step(in).target.has_value());
    CHECK(task.reset(t).status.is_ok());
    CHECK(task.state() == TaskState::kIdle);
  }
  SECTION("robot fault → FAULT, nothing commanded; abort refused") {
    RobotState r = ready_state(task.home_joints(), t);
    r.operating_state.state = OperatingState::kFault;
    in.robot = &r;
    t += from_seconds(0.04);
    in.now = t;
    CHECK_FALSE(task.step(in).target.has_value());
    CHECK(task.state() == TaskState::kFault);
    CHECK_FALSE(task.abort(t).status.is_ok());
    CHECK(task.reset(t).status.is_ok());
  }
  SECTION("stale robot → hold") {
    RobotState r = ready_state(task.home_joints(), t);
    r.stale = true;
    in.robot = &r;
    t += from_seconds(0.04);
    in.now = t;
    const TaskStepResult stepped = task.step(in);
    CHECK_FALSE(stepped.target.has_value());
    REQUIRE(stepped.events.size() == 1);
    CHECK(stepped.events.back().reason == "robot_stale");
  }
  SECTION("abort from FOLLOWING") {
    REQUIRE(task.abort(t).status.is_ok());
    CHECK(task.state() == TaskState::kAborted);
    CHECK(task.start(t).status.is_ok());  // a new start after an abort
  }
}

TEST_CASE("task: a needle moved at the pre-grasp or on the final approach is followed again",
          "[control][task]") {
  // The assistant may move the needle after the plan, also when the tool is already near it
  // (e.g. a fresh simulated scene's first waypoint move, 1 s after `reset`). Closing the jaws
  // where it was is a certain miss (grasp_failed): the task must notice and follow it again.
  const NeedleModel needle;
  const TaskConfig config = load_task_config(default_task_config_path(shipped_config_dir()));
  const Pose X_RW = scene_X_RW();
  const Pose X_RE = X_RW * scene_X_WE();
  TaskController task(psm_model(), needle, config, X_RE, X_RW);
  const auto observe = [&](const Vector3& p_W, Timestamp stamp) {
    const Pose X_EN = X_RE.inverse() * X_RW * needle_X_WN(p_W);
    PerceptionOutput p = tracked_needle(X_EN, stamp);
    for (const MarkerId id : kAllMarkers) {
      Marker3d& m = p.markers_E[static_cast<std::size_t>(id)];
      m.valid = true;
      m.p_E = X_EN * needle.marker_N(id);
    }
    return p;
  };
  const TaskPhase move_in = GENERATE(TaskPhase::kAlign, TaskPhase::kFinalApproach);
  INFO("needle moved in phase " << task_phase_name(move_in));

  Timestamp t = from_seconds(1.0);
  REQUIRE(task.start(t).status.is_ok());
  Vector3 p_W(0.05, 0.05, 0.035);
  bool moved = false;
  std::optional<JointTarget> last;
  PerceptionOutput p;
  for (int k = 0; k < 200 && !moved; ++k) {
    t += from_seconds(0.04);
    p = observe(p_W, t);
    // The arm tracks the target perfectly.
    const RobotState r = ready_state(last ? last->q : task.home_joints(), t);
    TaskInput in;
    in.now = t;
    in.robot = &r;
    in.perception = &p;
    if (std::optional<JointTarget> target = task.step(in).target) last = target;
    REQUIRE(task.state() != TaskState::kGrasping);
    if (task.state() == TaskState::kApproaching && task.telemetry().phase == move_in) {
      p_W += Vector3(0.0, 0.012, 0.008);  // 14 mm, as a waypoint move of the assistant
      moved = true;
    }
  }
  REQUIRE(moved);
  bool replanned = false;
  TaskEvents events;
  for (int k = 0; k < 30 && !replanned; ++k) {
    t += from_seconds(0.04);
    p = observe(p_W, t);
    const RobotState r = ready_state(last ? last->q : task.home_joints(), t);
    TaskInput in;
    in.now = t;
    in.robot = &r;
    in.perception = &p;
    TaskStepResult stepped = task.step(in);
    append_task_events(events, std::move(stepped.events));
    if (stepped.target) last = stepped.target;
    REQUIRE(task.state() != TaskState::kGrasping);  // closing where the needle was
    replanned = task.state() == TaskState::kFollowing;
  }
  REQUIRE(replanned);
  REQUIRE_FALSE(events.empty());
  CHECK(events.back().reason == "needle_moved");
  CHECK(last->jaw_rad == config.grasp.jaw_open_rad);  // backs off with the jaws open
}

TEST_CASE("task config: defaults load and a bad field is named", "[control][config]") {
  const TaskConfig c = load_task_config(default_task_config_path(shipped_config_dir()));
  CHECK(c.follow.offset_W_z_m == Approx(0.025));
  CHECK(c.grasp.arc_fraction_from_tip == Approx(2.0 / 3.0));
  const auto dir = std::filesystem::temp_directory_path() / "needlepick_task_config_test";
  std::filesystem::create_directories(dir);
  const auto write = [&](const std::string& text) {
    const auto p = dir / "task.json";
    std::ofstream(p) << text;
    return p;
  };
  const std::string head = R"({"$schema": "schemas/task.schema.json", "version": 1, )";
  try {
    load_task_config(write(head + R"("pbvs": {"max_speed_m_s": -1}})"));
    FAIL("accepted a negative speed");
  } catch (const ConfigError& e) {
    CHECK(std::string(e.what()).find("max_speed_m_s") != std::string::npos);
  }
  try {
    load_task_config(write(head + R"("grasp": {"arc_fraction": 0.5}})"));
    FAIL("accepted an unknown field");
  } catch (const ConfigError& e) {
    CHECK(std::string(e.what()).find("arc_fraction") != std::string::npos);
  }
  try {
    load_task_config(write(head + R"("motion": {"max_velocity": [1, 2, 3]}})"));
    FAIL("accepted three velocities");
  } catch (const ConfigError& e) {
    CHECK(std::string(e.what()).find("max_velocity") != std::string::npos);
  }
  CHECK_THROWS_AS(load_task_config(dir / "missing.json"), ConfigError);
  std::filesystem::remove_all(dir);
}
