#include "control/task_controller.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <stdexcept>

namespace needlepick::control {
namespace {

/// The final approach and the lift accelerate at this rate. Unit: m/s².
constexpr double kLineAcceleration_m_s2 = 0.3;
/// Settling allowance after a trajectory ends before the next phase. Unit: s.
constexpr double kSettle_s = 0.06;
/// FOLLOWING without a fresh needle for this long moves the tool back to the task home. Unit: s.
constexpr double kUnseenRetreat_s = 1.5;
/// FOLLOWING plans the grasp once the corrected tip is this near the follow point. Unit: m.
constexpr double kFollowReached_m = 0.01;
/// Grasp attempts before giving up (ABORTED).
constexpr int kMaxGraspAttempts = 2;

bool robot_ready(const RobotState& s) {
  return !s.stale && s.operating_state.state == OperatingState::kEnabled &&
         s.operating_state.is_homed && s.measured_js.position.all_finite();
}

}  // namespace

const char* task_event_level(TaskState to) {
  if (to == TaskState::kFault) return "error";
  if (to == TaskState::kAborted) return "warning";
  return "info";
}

std::string task_event_text(const TaskEvent& e) {
  if (e.from != e.to) {
    return std::string(task_state_name(e.from)) + " -> " + std::string(task_state_name(e.to)) +
           " (" + e.reason + ")";
  }
  return e.reason + (e.detail.empty() ? "" : ": " + e.detail);
}

void append_task_events(TaskEvents& to, TaskEvents&& from) {
  to.insert(to.end(), std::make_move_iterator(from.begin()), std::make_move_iterator(from.end()));
  from.clear();
}

std::string_view task_state_name(TaskState s) {
  switch (s) {
    case TaskState::kIdle:
      return "IDLE";
    case TaskState::kFollowing:
      return "FOLLOWING";
    case TaskState::kApproaching:
      return "APPROACHING";
    case TaskState::kGrasping:
      return "GRASPING";
    case TaskState::kReturning:
      return "RETURNING";
    case TaskState::kDone:
      return "DONE";
    case TaskState::kAborted:
      return "ABORTED";
    case TaskState::kFault:
      return "FAULT";
  }
  return "UNKNOWN";
}

std::string_view task_phase_name(TaskPhase p) {
  switch (p) {
    case TaskPhase::kNone:
      return "none";
    case TaskPhase::kToPreGrasp:
      return "to_pre_grasp";
    case TaskPhase::kAlign:
      return "align";
    case TaskPhase::kFinalApproach:
      return "final_approach";
    case TaskPhase::kClose:
      return "close";
    case TaskPhase::kLift:
      return "lift";
    case TaskPhase::kVerify:
      return "verify";
    case TaskPhase::kHome:
      return "home";
    case TaskPhase::kRetreat:
      return "retreat";
  }
  return "unknown";
}

TaskController::TaskController(const PsmModel& model, const NeedleModel& needle,
                               const TaskConfig& config, const Pose& X_RE, const Pose& X_RW)
    : model_(model),
      needle_(needle),
      config_(config),
      X_RE_(X_RE),
      X_RW_(X_RW),
      up_R_(X_RW.linear().col(2)),
      pbvs_(config.pbvs),
      stationarity_(config.stationarity),
      planner_(model, needle, config.grasp),
      tool_correction_(model, config.tool_loop, X_RE),
      motion_monitor_(needle, config.stationarity, X_RE),
      grasp_verifier_(needle, X_RE, up_R_, config.motion.lift_m, config.safety.needle_max_age_s) {
  validate(config);
  if (!X_RE.matrix().allFinite() || !X_RW.matrix().allFinite()) {
    throw std::invalid_argument("task: non-finite calibration");
  }
  // Jaws pointing down (z_T = −z_W), x_T along x_W.
  R_follow_.col(2) = -up_R_;
  R_follow_.col(0) = X_RW_.linear().col(0);
  R_follow_.col(1) = R_follow_.col(2).cross(R_follow_.col(0));
  // The task home is commanded as is: no tool correction is known yet.
  Pose X_RkT_home = Pose::Identity();
  X_RkT_home.linear() = R_follow_;
  X_RkT_home.translation() = X_RW_ * config.motion.home_W_m;
  Pose X_RkK = X_RkT_home;
  X_RkK.translate(Vector3(0.0, 0.0, -model.config().jaw_tip_offset_m));
  const Result<IkSolution> home =
      model.inverse(X_RkK, JointPositions{0.0, 0.0, 0.1, 0.0, 0.0, 0.0});
  if (!home) {
    throw std::invalid_argument("task: motion.home_W_m is unreachable: " + home.status().message());
  }
  q_home_ = home->joints;
}

void TaskController::transition(TaskEvents& events, Timestamp now, TaskStateData next,
                                std::string reason, std::string detail) {
  events.push_back({now, state(), task_state_of(next), std::move(reason), std::move(detail)});
  state_ = std::move(next);
  telemetry_.state = state();
  telemetry_.phase = task_phase_of(state_);
}

TaskCommandResult TaskController::start(Timestamp now) {
  TaskCommandResult r;
  const TaskState s = state();
  if (s != TaskState::kIdle && s != TaskState::kDone && s != TaskState::kAborted) {
    r.status = Status(StatusCode::kFailedPrecondition,
                      "start refused in state " + std::string(task_state_name(s)));
    return r;
  }
  started_at_ = now;
  stationarity_.reset();
  pbvs_.reset();
  telemetry_.plan.reset();
  telemetry_.grasp_closed_at.reset();
  telemetry_.grasp_attempts = 0;
  last_target_.valid = false;
  last_target_.jaw_rad = 0.0;
  robot_was_fresh_ = true;
  transition(r.events, now, task_states::Following{}, "start");
  return r;
}

TaskCommandResult TaskController::abort(Timestamp now, std::string_view why) {
  TaskCommandResult r;
  if (state() == TaskState::kFault) {
    r.status = Status(StatusCode::kFailedPrecondition, "abort refused: the task is in FAULT");
    return r;
  }
  transition(r.events, now, task_states::Aborted{}, std::string(why));
  return r;
}

TaskCommandResult TaskController::fault(Timestamp now, std::string_view why, std::string detail) {
  TaskCommandResult r;
  const TaskState s = state();
  if (s == TaskState::kIdle || s == TaskState::kDone || s == TaskState::kAborted ||
      s == TaskState::kFault) {
    r.status = Status(StatusCode::kFailedPrecondition,
                      "fault refused in state " + std::string(task_state_name(s)));
    return r;
  }
  transition(r.events, now, task_states::Fault{}, std::string(why), std::move(detail));
  return r;
}

TaskCommandResult TaskController::reset(Timestamp now) {
  TaskCommandResult r;
  const TaskState s = state();
  if (s != TaskState::kAborted && s != TaskState::kDone && s != TaskState::kFault &&
      s != TaskState::kIdle) {
    r.status =
        Status(StatusCode::kFailedPrecondition,
               "reset refused in state " + std::string(task_state_name(s)) + " (abort first)");
    return r;
  }
  transition(r.events, now, task_states::Idle{}, "reset");
  return r;
}

bool TaskController::needle_fresh(const TaskInput& in) const {
  if (in.perception == nullptr) return false;
  const PerceptionOutput& p = *in.perception;
  return p.needle.state != NeedleTrackState::kLost &&
         to_seconds(in.now - p.capture_stamp) <= config_.safety.needle_max_age_s &&
         p.needle.X_EN.matrix().allFinite();
}

JointTarget TaskController::make_target(Timestamp now, const JointPositions& q, double jaw_rad,
                                        double horizon_s) {
  JointTarget t;
  t.q = q;
  t.jaw_rad = jaw_rad;
  t.stamp = now;
  t.reach_by = now + from_seconds(horizon_s);
  t.seq = ++last_target_.seq;
  last_target_.q = t.q;
  last_target_.valid = true;
  last_target_.jaw_rad = jaw_rad;
  return t;
}

std::optional<JointTarget> TaskController::target_for_tip(const StepContext& s,
                                                          const Vector3& p_R_tip,
                                                          const Rotation& R_RT, double jaw_rad,
                                                          double horizon_s) {
  // Commanded in kinematic coordinates: the true tip at p_R_tip is p_R_tip − δ_R in Rk.
  Pose X_RkK = Pose::Identity();
  X_RkK.linear() = R_RT;
  X_RkK.translation() = p_R_tip - tool_correction_.delta_R();
  X_RkK.translate(Vector3(0.0, 0.0, -model_.config().jaw_tip_offset_m));
  const Result<IkSolution> ik = model_.inverse(X_RkK, s.q);
  if (!ik) {
    s.events.push_back({s.now, state(), state(), "ik_failed", ik.status().message()});
    return std::nullopt;
  }
  return make_target(s.now, ik->joints, jaw_rad, horizon_s);
}

std::optional<JointTarget> TaskController::target_on_line(const StepContext& s,
                                                          const LinearTrajectory& line_Rk,
                                                          const Rotation& R_RkT,
                                                          const std::optional<Vector3>& offset_R,
                                                          double jaw_rad) {
  // The jaw tip one frame ahead on the line, which was laid out in Rk. With an offset the line
  // moves with what the tool loop learnt since it was laid out: a cable-driven joint that
  // reverses on the way takes up its play, and the tool band shows it.
  Pose X_RkK = Pose::Identity();
  X_RkK.linear() = R_RkT;
  X_RkK.translation() = line_Rk.position(s.now + from_seconds(frame_period_s_));
  if (offset_R) X_RkK.translation() += *offset_R;
  X_RkK.translate(Vector3(0.0, 0.0, -model_.config().jaw_tip_offset_m));
  const Result<IkSolution> ik = model_.inverse(X_RkK, last_target_.q);
  if (!ik) {
    s.events.push_back({s.now, state(), state(), "ik_failed", ik.status().message()});
    return std::nullopt;
  }
  return make_target(s.now, ik->joints, jaw_rad, frame_period_s_);
}

TaskStepResult TaskController::step(const TaskInput& in) {
  TaskStepResult result;
  result.target = step_any(in, result.events);
  telemetry_.state = state();
  telemetry_.phase = task_phase_of(state_);
  return result;
}

std::optional<JointTarget> TaskController::step_any(const TaskInput& in, TaskEvents& events) {
  const Timestamp now = in.now;
  const double dt =
      last_step_ ? std::clamp(to_seconds(now - *last_step_), 1e-4, 0.2) : frame_period_s_;
  if (last_step_ && now > *last_step_) frame_period_s_ = std::clamp(dt, 0.005, 0.1);
  last_step_ = now;

  const TaskState s = state();
  if (in.robot == nullptr) return std::nullopt;
  const RobotState& robot = *in.robot;
  if (robot.operating_state.state == OperatingState::kFault && s != TaskState::kFault &&
      s != TaskState::kIdle) {
    transition(events, now, task_states::Fault{}, "robot_fault", robot.operating_state.sub_state);
    return std::nullopt;
  }
  if (s == TaskState::kIdle || s == TaskState::kDone || s == TaskState::kFault) {
    return std::nullopt;
  }
  if (!robot_ready(robot)) {
    if (robot_was_fresh_) {
      events.push_back({now, s, s, "robot_stale", "robot state stale or arm not ready: holding"});
    }
    robot_was_fresh_ = false;
    return std::nullopt;
  }
  robot_was_fresh_ = true;
  const JointPositions& q = robot.measured_js.position;
  if (auto* aborted = std::get_if<task_states::Aborted>(&state_)) {
    // Hold at the measured position, once; afterwards the joint stage keeps holding it.
    if (aborted->hold_sent) return std::nullopt;
    aborted->hold_sent = true;
    return make_target(now, q, robot.jaw_measured_js.position_rad, 0.0);
  }
  if (to_seconds(now - started_at_) > config_.safety.task_timeout_s) {
    transition(events, now, task_states::Aborted{.hold_sent = true}, "timeout");
    return make_target(now, q, robot.jaw_measured_js.position_rad, 0.0);
  }
  const StepContext ctx{in, now, q, events};
  observe(ctx);
  if (auto* st = std::get_if<task_states::Following>(&state_)) return step_following(ctx, *st);
  if (auto* st = std::get_if<task_states::Approaching>(&state_)) {
    return step_approaching(ctx, *st);
  }
  if (auto* st = std::get_if<task_states::Grasping>(&state_)) return step_grasping(ctx, *st);
  if (auto* st = std::get_if<task_states::Returning>(&state_)) return step_returning(ctx, *st);
  return std::nullopt;
}

void TaskController::observe(const StepContext& s) {
  const TaskInput& in = s.in;
  const bool new_frame =
      in.perception != nullptr && in.perception->capture_stamp != last_perception_stamp_;
  if (new_frame) {
    last_perception_stamp_ = in.perception->capture_stamp;
    tool_correction_.update(s.now, in.tool, in.perception,
                            in.tool_joints != nullptr ? *in.tool_joints : s.q);
    telemetry_.tool_observations = tool_correction_.observations();
  }
  const bool fresh = needle_fresh(in);
  if (new_frame && fresh && in.perception->needle.state == NeedleTrackState::kTracked) {
    const Vector3 p_R_mid =
        X_RE_ * (in.perception->needle.X_EN * needle_.marker_N(MarkerId::kMiddle));
    stationarity_.add(p_R_mid, in.perception->capture_stamp);
  } else if (new_frame && !fresh) {
    stationarity_.reset();
  }
  telemetry_.needle_still = stationarity_.still(s.now);
  telemetry_.needle_spread_m = stationarity_.spread_m(s.now);

  const Pose X_RkT_fk = model_.forward_tool_tip(s.q);
  telemetry_.tip_fk_Rk = X_RkT_fk.translation();
  telemetry_.tip_corrected_R = X_RkT_fk.translation() + tool_correction_.delta_R();
  telemetry_.tool_correction_R = tool_correction_.delta_R();
  telemetry_.tool_correction_valid = tool_correction_.valid();
}

std::optional<JointTarget> TaskController::step_following(const StepContext& s,
                                                          task_states::Following& st) {
  const TaskInput& in = s.in;
  if (!needle_fresh(in)) {
    if (st.needle_was_fresh) {
      const bool lost =
          in.perception == nullptr || in.perception->needle.state == NeedleTrackState::kLost;
      s.events.push_back(
          {s.now, state(), state(), lost ? "needle_lost" : "needle_stale", "holding"});
    }
    st.needle_was_fresh = false;
    pbvs_.reset();
    if (!st.unseen_since) st.unseen_since = s.now;
    if (to_seconds(s.now - *st.unseen_since) >= kUnseenRetreat_s) return retreat(s, st);
    return std::nullopt;  // hold
  }
  st.needle_was_fresh = true;
  st.unseen_since.reset();
  st.retreating = false;
  const Pose X_RN = X_RE_ * in.perception->needle.X_EN;
  const Vector3 p_R_mid = X_RN * needle_.marker_N(MarkerId::kMiddle);
  const Vector3 target_R = p_R_mid + config_.follow.offset_W_z_m * up_R_;
  telemetry_.target_R = target_R;
  const Vector3 error_R = target_R - telemetry_.tip_corrected_R;
  telemetry_.pbvs_error_R = error_R;

  // Still, tracked with all three markers, and the follow point reached: plan the grasp.
  if (telemetry_.needle_still && in.perception->needle.state == NeedleTrackState::kTracked &&
      error_R.norm() < kFollowReached_m) {
    if (std::optional<JointTarget> t = plan_grasp(s, X_RN, p_R_mid)) return t;
  }
  const Vector3 v_R = pbvs_.step(error_R, frame_period_s_);
  const Vector3 next_R = telemetry_.tip_corrected_R + v_R * frame_period_s_;
  // The jaws stay as they are: closing them here, after a retry or a moved needle left the tool
  // at the needle with open jaws, could catch the needle by accident.
  return target_for_tip(s, next_R, R_follow_, last_target_.jaw_rad, frame_period_s_);
}

std::optional<JointTarget> TaskController::retreat(const StepContext& s,
                                                   task_states::Following& st) {
  // Unseen for a while: the tool, hovering where the needle was, may be what hides it from the
  // camera. Move back to the task home along a planned joint trajectory (no perception
  // involved) and wait there; following resumes from wherever the tool is once the needle is
  // seen again.
  if (!st.retreating) {
    const JointPositions& from = last_target_.valid ? last_target_.q : s.q;
    if ((from.vector() - q_home_.vector()).norm() < 1e-4) return std::nullopt;
    st.retreating = true;
    s.events.push_back({s.now, state(), state(), "retreat",
                        "needle unseen for " +
                            std::to_string(to_seconds(s.now - *st.unseen_since)) +
                            " s: back to the task home"});
    st.retreat = JointTrajectory(from, q_home_, s.now, config_.motion.max_velocity,
                                 config_.motion.max_acceleration);
  }
  if (st.retreat.finished(s.now)) return std::nullopt;
  return make_target(s.now, st.retreat.position(s.now + from_seconds(frame_period_s_)),
                     last_target_.jaw_rad, frame_period_s_);
}

std::optional<JointTarget> TaskController::plan_grasp(const StepContext& s, const Pose& X_RN,
                                                      const Vector3& p_R_mid) {
  const Result<GraspPlan> plan = planner_.plan(X_RN, tool_correction_.delta_R(), s.q);
  if (!plan) {
    s.events.push_back({s.now, state(), state(), "grasp_unreachable", plan.status().message()});
    stationarity_.reset();  // try again after another still window
    return std::nullopt;
  }
  telemetry_.plan = *plan;
  motion_monitor_.arm(*s.in.perception, p_R_mid);
  ++telemetry_.grasp_attempts;
  task_states::Approaching next;
  next.phase_started = s.now;
  next.to_pre_grasp = JointTrajectory(last_target_.valid ? last_target_.q : s.q, plan->q_pre, s.now,
                                      config_.motion.max_velocity, config_.motion.max_acceleration);
  const Timestamp ahead = s.now + from_seconds(frame_period_s_);
  const JointPositions q_next = next.to_pre_grasp.position(ahead);
  transition(s.events, s.now, std::move(next), "needle_still",
             "tilt " + std::to_string(plan->tilt_rad) + " rad, twist " +
                 std::to_string(plan->twist_rad) + " rad");
  return make_target(s.now, q_next, config_.grasp.jaw_open_rad, frame_period_s_);
}

std::optional<JointTarget> TaskController::leave_approach(const StepContext& s, std::string reason,
                                                          std::string detail) {
  stationarity_.reset();
  pbvs_.reset();
  transition(s.events, s.now, task_states::Following{}, std::move(reason), std::move(detail));
  return make_target(s.now, s.q, config_.grasp.jaw_open_rad, frame_period_s_);
}

std::optional<JointTarget> TaskController::step_approaching(const StepContext& s,
                                                            task_states::Approaching& st) {
  const TaskInput& in = s.in;
  const Timestamp now = s.now;
  const GraspPlan& plan = *telemetry_.plan;
  const double period = frame_period_s_;
  if (in.perception == nullptr ||
      to_seconds(now - in.perception->capture_stamp) > config_.safety.needle_max_age_s) {
    // No current image (camera outage, late frames): do not carry on towards where the needle
    // was. Stop here and follow again; the grasp is re-planned once it is seen still. (The
    // needle itself may be partly hidden by the jaws near the grasp: only the images' age
    // counts here.)
    return leave_approach(s, "needle_stale", "approach stopped");
  }
  if (needle_fresh(in) && motion_monitor_.moved(*in.perception, st.phase == TaskPhase::kToPreGrasp,
                                                telemetry_.tip_corrected_R)) {
    return leave_approach(s, "needle_moved", "");
  }
  const Pose X_RkT_fk = model_.forward_tool_tip(s.q);
  switch (st.phase) {
    case TaskPhase::kToPreGrasp: {
      telemetry_.target_R = plan.X_RT_pre.translation();
      telemetry_.pbvs_error_R = plan.X_RT_pre.translation() - telemetry_.tip_corrected_R;
      if (!st.to_pre_grasp.finished(now)) {
        return make_target(now, st.to_pre_grasp.position(now + from_seconds(period)),
                           config_.grasp.jaw_open_rad, period);
      }
      st.phase = TaskPhase::kAlign;
      st.phase_started = now;
      [[fallthrough]];
    }
    case TaskPhase::kAlign: {
      // Re-aim at the pre-grasp with the newest tool correction until the corrected tip is
      // there (the tool loop converges while the band is in view), or the time is up.
      telemetry_.target_R = plan.X_RT_pre.translation();
      const Vector3 error_R = plan.X_RT_pre.translation() - telemetry_.tip_corrected_R;
      telemetry_.pbvs_error_R = error_R;
      const bool settled = to_seconds(now - st.phase_started) >= kSettle_s;
      const bool timed_out = to_seconds(now - st.phase_started) > config_.motion.align_timeout_s;
      if (!((settled && error_R.norm() <= config_.motion.align_tolerance_m) || timed_out)) {
        return target_for_tip(s, plan.X_RT_pre.translation(), plan.X_RT_pre.linear(),
                              config_.grasp.jaw_open_rad, period);
      }
      if (timed_out) {
        s.events.push_back({now, state(), state(), "align_timeout",
                            "error " + std::to_string(error_R.norm()) + " m"});
      }
      st.phase = TaskPhase::kFinalApproach;
      st.phase_started = now;
      st.delta_frozen_R = tool_correction_.delta_R();
      st.R_RkT_hold = plan.X_RkT_grasp.linear();
      // The line runs in Rk from where the kinematics put the tool to the grasp.
      st.line_Rk = LinearTrajectory(X_RkT_fk.translation(),
                                    plan.X_RT_grasp.translation() - st.delta_frozen_R, now,
                                    config_.motion.approach_speed_m_s, kLineAcceleration_m_s2);
      [[fallthrough]];
    }
    case TaskPhase::kFinalApproach: {
      telemetry_.target_R = plan.X_RT_grasp.translation();
      telemetry_.pbvs_error_R = plan.X_RT_grasp.translation() - telemetry_.tip_corrected_R;
      if (st.line_Rk.finished(now - from_seconds(kSettle_s))) return close_jaws(s);
      return target_on_line(s, st.line_Rk, st.R_RkT_hold,
                            st.delta_frozen_R - tool_correction_.delta_R(),
                            config_.grasp.jaw_open_rad);
    }
    default:
      return std::nullopt;
  }
}

std::optional<JointTarget> TaskController::close_jaws(const StepContext& s) {
  telemetry_.grasp_closed_at = s.now;
  grasp_verifier_.arm(s.in.perception, telemetry_.plan->X_RN);
  task_states::Grasping next;
  next.phase_started = s.now;
  transition(s.events, s.now, std::move(next), "at_grasp_pose");
  return make_target(s.now, last_target_.q, config_.grasp.jaw_closed_rad,
                     config_.motion.jaw_close_s);
}

std::optional<JointTarget> TaskController::step_grasping(const StepContext& s,
                                                         task_states::Grasping& st) {
  const Timestamp now = s.now;
  switch (st.phase) {
    case TaskPhase::kClose: {
      if (to_seconds(now - st.phase_started) < config_.motion.jaw_close_s + kSettle_s) {
        return std::nullopt;  // closing
      }
      s.events.push_back({now, state(), state(), "grasp_closed", ""});
      st.phase = TaskPhase::kLift;
      st.phase_started = now;
      const Pose X_RkT = model_.forward_tool_tip(last_target_.q);
      st.R_RkT_hold = X_RkT.linear();
      // Up is the same direction in R and Rk (they differ by a translation).
      st.lift_Rk =
          LinearTrajectory(X_RkT.translation(), X_RkT.translation() + config_.motion.lift_m * up_R_,
                           now, config_.motion.approach_speed_m_s, kLineAcceleration_m_s2);
      [[fallthrough]];
    }
    case TaskPhase::kLift: {
      if (!st.lift_Rk.finished(now - from_seconds(kSettle_s))) {
        return target_on_line(s, st.lift_Rk, st.R_RkT_hold, std::nullopt,
                              config_.grasp.jaw_closed_rad);
      }
      st.phase = TaskPhase::kVerify;
      st.phase_started = now;
      [[fallthrough]];
    }
    case TaskPhase::kVerify:
      return after_verdict(s, grasp_verifier_.check(now, s.in.perception, st.phase_started));
    default:
      return std::nullopt;
  }
}

std::optional<JointTarget> TaskController::after_verdict(const StepContext& s,
                                                         GraspVerdict verdict) {
  const Timestamp now = s.now;
  const double period = frame_period_s_;
  switch (verdict) {
    case GraspVerdict::kWaiting:
      return std::nullopt;
    case GraspVerdict::kLifted: {
      s.events.push_back({now, state(), state(), "grasp_verified", ""});
      task_states::Returning next;
      next.home = JointTrajectory(last_target_.q, q_home_, now, config_.motion.max_velocity,
                                  config_.motion.max_acceleration);
      const JointPositions q_next = next.home.position(now + from_seconds(period));
      transition(s.events, now, std::move(next), "grasp_verified");
      return make_target(now, q_next, config_.grasp.jaw_closed_rad, period);
    }
    case GraspVerdict::kNoView:
      // Never open jaws that may hold the needle without having seen that they do not: with
      // no view at all (the needle hidden), give up holding it.
      s.events.push_back(
          {now, state(), state(), "grasp_not_verified", "no view of the needle after the lift"});
      transition(s.events, now, task_states::Aborted{.hold_sent = true}, "grasp_unverified");
      return make_target(now, last_target_.q, config_.grasp.jaw_closed_rad, period);
    case GraspVerdict::kNotLifted:
      break;
  }
  s.events.push_back(
      {now, state(), state(), "grasp_not_verified", "the needle did not rise with the jaws"});
  if (telemetry_.grasp_attempts >= kMaxGraspAttempts) {
    transition(s.events, now, task_states::Aborted{}, "grasp_failed");
    return make_target(now, last_target_.q, config_.grasp.jaw_open_rad, period);
  }
  // Open and go back to following for another attempt.
  stationarity_.reset();
  pbvs_.reset();
  transition(s.events, now, task_states::Following{}, "retry");
  return make_target(now, last_target_.q, config_.grasp.jaw_open_rad, config_.motion.jaw_open_s);
}

std::optional<JointTarget> TaskController::step_returning(const StepContext& s,
                                                          task_states::Returning& st) {
  if (st.home.finished(s.now - from_seconds(kSettle_s))) {
    transition(s.events, s.now, task_states::Done{}, "returned");
    return std::nullopt;
  }
  return make_target(s.now, st.home.position(s.now + from_seconds(frame_period_s_)),
                     config_.grasp.jaw_closed_rad, frame_period_s_);
}

}  // namespace needlepick::control
