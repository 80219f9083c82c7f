#include "evaluation/lockstep_trial.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <opencv2/core.hpp>

#include "calibration/transform_file.h"
#include "control/arm_bringup.h"
#include "control/joint_controller.h"
#include "control/task_controller.h"
#include "core/config.h"
#include "evaluation/trial_recording.h"
#include "firmware_sim/backend/sim_robot_io.h"
#include "firmware_sim/world/grasp_outcome.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "vision/perception.h"
#include "vision/stereo_resync.h"
#include "vision/tool_marker_observer.h"
#include "vision/triangulator.h"

namespace needlepick::evaluation {
namespace {

/// Control tick (the joint stage's 1 kHz).
constexpr Duration kTick = std::chrono::milliseconds(1);
/// The arm is enabled, homed and brought to the task home within this time; the assistant
/// starts moving the needle only after it. Unit: s.
constexpr double kBringup_s = 3.0;
/// Perception runs this long before the start command so that tracking is initialised.
constexpr double kWarmup_s = 0.4;
/// The assistant's transition to the trial's pose begins this long after the start.
constexpr double kMoveDelay_s = 0.2;
/// Camera fault episodes begin within this window after the start command (the needle's
/// transition, the following and the approach). Unit: s.
constexpr double kFaultWindowBegin_s = 0.2;
constexpr double kFaultWindowEnd_s = 3.5;
/// needle_moves: the first pose is held this long before the assistant moves again. Unit: s.
constexpr double kMoveAgainMin_s = 0.7;
constexpr double kMoveAgainMax_s = 1.5;
/// kinematic_bias: the arm's kinematic error model scaled by this.
constexpr double kBiasScale = 3.0;
/// After ABORTED/FAULT the arm must stay still: watched for this long after a settling time.
constexpr double kHoldSettle_s = 0.2;
constexpr double kHoldWatch_s = 1.0;
constexpr double kHoldStill_m = 0.0005;
/// A target this close to the measured joints holds rather than moves (rad, m mixed: a norm
/// of joint differences, like the joint stage's own).
constexpr double kHoldTargetTolerance = 1e-4;

}  // namespace

TrialSetup load_trial_setup(const SetupPaths& p) {
  TrialSetup s;
  s.kinematics = load_psm_kinematics(p.kinematics);
  s.firmware_file = p.firmware_sim;
  s.firmware = sim_arm::load_firmware_sim_config(p.firmware_sim, p.config_dir);
  s.scene = sim_world::load_scene_config(p.scene);
  s.camera = sim_world::load_synthetic_source_config(p.camera, p.config_dir);
  s.true_rig = StereoRig::load(s.camera.camera_calibration);
  if (s.camera.width_px > 0) {
    s.true_rig =
        sim_world::rig_for_resolution(*s.true_rig, cv::Size(s.camera.width_px, s.camera.height_px));
  }
  s.calibrated_rig = StereoRig::load(p.stereo_calibration, s.true_rig->image_size());
  s.X_EW_calibrated = load_transform(p.X_EW, "X_EW");
  s.X_RW_calibrated = load_transform(p.X_RW, "X_RW");
  s.vision = load_vision_config(p.vision);
  s.task = control::load_task_config(p.task);
  const std::filesystem::path methods =
      p.methods.empty() ? default_methods_config_path(p.config_dir) : p.methods;
  s.methods = load_methods(methods, load_json_file(p.task), p.task.string());
  return s;
}

void make_ideal(TrialSetup& setup) {
  sim_arm::make_ideal(setup.firmware);
  setup.scene = sim_world::make_ideal(setup.scene);
  sim_world::make_ideal(setup.camera.renderer);
}

struct TrialRunner::Impl {
  explicit Impl(const TrialSetup& s)
      : setup(s),
        renderer(s.scene, *s.true_rig, s.camera.renderer, 1),
        perception(*s.calibrated_rig, s.vision),
        triangulator(*s.calibrated_rig, s.vision.triangulator),
        tool_observer(perception.rig(), triangulator),
        model(s.kinematics),
        needle_model(s.vision.needle) {}

  const TrialSetup& setup;
  sim_world::StereoRenderer renderer;
  Perception perception;
  Triangulator triangulator;
  ToolMarkerObserver tool_observer;
  PsmModel model;
  NeedleModel needle_model;
  cv::Mat left, right;
  sim_world::RenderTruth truth;
};

TrialRunner::TrialRunner(const TrialSetup& setup) : impl_(std::make_unique<Impl>(setup)) {}
TrialRunner::~TrialRunner() = default;

TrialResult TrialRunner::run(int index, std::uint64_t seed, bool tool_loop, FaultKind fault,
                             const std::filesystem::path& record, std::uint64_t record_epoch_ns) {
  TrialMethod method = *find_method(impl_->setup.methods, "needlepick");
  method.task.tool_loop.enabled = tool_loop;
  return run(index, seed, method, fault, record, record_epoch_ns);
}

TrialResult TrialRunner::run(int index, std::uint64_t seed, const TrialMethod& method,
                             FaultKind fault, const std::filesystem::path& record,
                             std::uint64_t record_epoch_ns) {
  Impl& m = *impl_;
  const TrialSetup& setup = m.setup;
  TrialResult result;
  result.trial = index;
  result.seed = seed;
  result.method = method.name;

  // The scene: the needle waits at its nominal pose during the bring-up, then the assistant
  // moves it to one random pose of the workspace box and holds it for the rest of the trial.
  sim_world::SceneConfig scene_config = setup.scene;
  auto& motion = scene_config.assistant;
  motion.script = sim_world::MotionScript::kWaypoints;
  motion.waypoints.initial_hold_s = kBringup_s + kWarmup_s + kMoveDelay_s;
  motion.waypoints.hold_min_s = 1000.0;
  motion.waypoints.hold_max_s = 1000.0;
  if (fault == FaultKind::kNeedleMoves) {
    motion.waypoints.first_hold_min_s = kMoveAgainMin_s;
    motion.waypoints.first_hold_max_s = kMoveAgainMax_s;
  }
  sim_world::Scene scene(scene_config, seed);

  sim_arm::FirmwareSimConfig firmware = setup.firmware;
  if (fault == FaultKind::kKinematicBias) {
    // The same arm (its arm_seed) with every part of its systematic error kBiasScale times
    // larger, switched on even when the configuration runs the ideal arm.
    sim_arm::ArmErrorConfig& e = firmware.arm.error;
    e.joint_offsets.enabled = e.backlash.enabled = e.cable_stretch.enabled =
        e.jaw_coupling.enabled = true;
    sim_arm::scale_arm_error(e, kBiasScale);
  }
  const std::unique_ptr<sim_backend::SimRobotIo> io =
      sim_backend::make_sim_robot_io(firmware, setup.firmware_file, seed ^ 0x9e3779b97f4a7c15ULL);
  sim_arm::SimulatedPsm& arm = io->arm();
  result.fault = std::string(fault_kind_name(fault));

  const control::TaskConfig& task_config = method.task;
  const Pose X_RE = setup.X_RW_calibrated * setup.X_EW_calibrated.inverse();
  control::TaskController task(m.model, m.needle_model, task_config, X_RE, setup.X_RW_calibrated);
  control::JointController joints(m.model, task_config.joint_control);
  m.perception.reset();

  const Duration frame_period = from_seconds(1.0 / setup.camera.frame_rate_hz);
  const Timestamp t_start = from_seconds(kBringup_s + kWarmup_s);
  const Timestamp t_perception = from_seconds(kBringup_s);
  // A trial that cannot grasp (marker_lost) must run into the task's own timeout.
  const double timeout_s =
      fault == FaultKind::kNone
          ? setup.trial_timeout_s
          : std::max(setup.trial_timeout_s, task_config.safety.task_timeout_s + 1.0);
  const Timestamp t_end = t_start + from_seconds(timeout_s);
  CameraFaults camera_faults(fault, seed, t_start + from_seconds(kFaultWindowBegin_s),
                             t_start + from_seconds(kFaultWindowEnd_s), frame_period);
  if (fault != FaultKind::kNone) result.fault_schedule = camera_faults.describe(t_start);
  StereoResync resync;

  // The recording: what `run --record` holds, on the simulated clock.
  std::unique_ptr<TrialRecording> recording;
  if (!record.empty()) {
    server::TelemetryContext context;
    context.model = &m.model;
    context.needle = &m.needle_model;
    context.X_RE = X_RE;
    context.X_RW = setup.X_RW_calibrated;
    context.backend = "sim";
    context.rig = &*setup.calibrated_rig;
    Result<std::unique_ptr<TrialRecording>> opened = TrialRecording::open(
        record, context, sim_world::board_corners(scene.planes_R()), record_epoch_ns);
    if (opened) {
      recording = std::move(opened).value();
    } else {
      result.recording_error = opened.status().message();
    }
  }
  pipeline::RobotSnapshot robot_snap;
  pipeline::PerceivedSnapshot perceived_snap;
  Timestamp tool_frame_stamp{0};
  // The task's events of the whole trial (it hands them over per call).
  control::TaskEvents task_events;
  std::size_t events_recorded = 0;
  control::JointControlMode joint_mode = control::JointControlMode::kIdle;

  // Bring-up: enable, home, then move to the task home.
  Timestamp now{0};
  if (Status s = io->configure(); !s) {
    result.reason = "bringup_failed";
    result.events.push_back("configure: " + s.message());
    return result;
  }
  if (Status s = io->activate(); !s) {
    result.reason = "bringup_failed";
    result.events.push_back("activate: " + s.message());
    return result;
  }
  // Enable and home through the same step object as `run` (control::ArmBringup), then move to
  // the task home.
  enum class Bringup { kEnableHome, kMoveHome, kReady } bringup = Bringup::kEnableHome;
  control::ArmBringup arm_bringup;
  arm_bringup.start(now);
  bool command_sent = false;

  Timestamp next_frame = t_perception;
  std::int64_t frame_index = 0;
  // The tracker (the method's perception timing): the frame waiting for it, when it can take
  // the next one, and the estimates on their way to the task.
  struct InFlight {
    Timestamp ready;
    PerceptionOutput output;
    StereoFrame frame;
    JointPositions joints;  // measured when the frame was captured
  };
  std::optional<StereoFrame> waiting;
  JointPositions waiting_joints;
  std::optional<StereoFrame> delivered;
  JointPositions delivered_joints;
  std::deque<InFlight> in_flight;
  const Duration tracker_period = from_seconds(1.0 / method.perception.rate_hz);
  const Duration tracker_latency = from_seconds(method.perception.latency_s);
  Timestamp tracker_free = t_perception;
  // The images are needed after perception only by the tool loop and the recording.
  const bool keep_images = task_config.tool_loop.enabled || !record.empty();
  Timestamp last_closure_stamp{-1};
  Timestamp last_task_step{0};
  std::optional<PerceptionOutput> last_perception;
  ToolMarkerObservation tool_obs;
  bool started = false;
  int attempts_seen = 0;
  bool was_moving = false;
  std::optional<Timestamp> rest_time;
  std::optional<Timestamp> done_time;
  std::uint64_t stale_motion = 0;
  std::string first_stale_motion;

  for (; now <= t_end; now += kTick) {
    // A failed read leaves the state stale: the joint stage commands nothing, the task holds.
    if (!io->read(now).is_ok()) ++result.robot_io_errors;
    const RobotState& state = io->state();
    scene.set_instrument(
        sim_world::instrument_state(arm.model(), arm.true_joints(), arm.true_jaw_rad()));
    scene.step(now);

    switch (bringup) {
      case Bringup::kEnableHome:
        if (const std::optional<StateCommand> c = arm_bringup.step(now, state)) {
          // A refused command is repeated by the bring-up.
          if (!io->state_command(*c).is_ok()) ++result.robot_io_errors;
        }
        if (arm_bringup.done()) {
          if (io->move_jp(task.home_joints()).is_ok()) {
            bringup = Bringup::kMoveHome;
            command_sent = false;
          } else {
            ++result.robot_io_errors;  // tried again at the next tick
          }
        }
        break;
      case Bringup::kMoveHome:
        if (!command_sent) {
          command_sent = true;  // the busy flag rises on the next state
        } else if (!state.operating_state.is_busy &&
                   (state.measured_js.position.vector() - task.home_joints().vector()).norm() <
                       1e-3) {
          bringup = Bringup::kReady;
        }
        break;
      case Bringup::kReady:
        break;
    }

    const bool frame_tick = now >= next_frame;
    if (frame_tick) {
      next_frame += frame_period;
      const sim_world::RenderState rs = sim_world::render_state(scene);
      m.renderer.render(rs, frame_index, m.left, m.right, m.truth);
      StereoFrame frame;
      frame.left = m.left;
      frame.right = m.right;
      frame.capture_stamp = now;
      frame.seq = static_cast<std::uint64_t>(frame_index);
      frame.left_index = frame.right_index = frame_index;
      frame.left_source_stamp = frame.right_source_stamp = now;
      ++frame_index;
      // The frames that reach the tracker now (none, this one, or a queue after a latency
      // spike), faults applied, eyes re-paired by their stamps. The tracker's queue holds one
      // frame: a newer one replaces a frame still waiting.
      for (const StereoFrame& f : camera_faults.push(frame, m.truth, now)) {
        std::optional<StereoFrame> paired = resync.push(f);
        if (!paired) {
          ++result.frames_refused;
          result.last_refusal = "no left/right pair with matching stamps";
          continue;
        }
        if (waiting) ++result.frames_skipped;
        // The images are the renderer's and the fault injector's buffers, valid until the next
        // frame: copied below only when the frame is still needed then.
        waiting = std::move(paired);
        waiting_joints = state.measured_js.position;
      }
      ++result.frames;
    }
    // The tracker takes the waiting frame once it is free (the method's rate); its estimate
    // reaches the task the method's latency later.
    if (waiting && now >= tracker_free) {
      tracker_free = std::max(tracker_free + tracker_period, now);
      Result<PerceptionOutput> out = m.perception.step(*waiting, now);
      if (out) {
        const Timestamp ready = now + tracker_latency;
        if (!keep_images) {
          waiting->left.release();
          waiting->right.release();
        } else if (ready >= next_frame) {  // after the buffers are reused
          waiting->left = waiting->left.clone();
          waiting->right = waiting->right.clone();
        }
        in_flight.push_back({ready, std::move(out).value(), std::move(*waiting), waiting_joints});
      } else {
        ++result.frames_refused;
        result.last_refusal = out.status().message();
      }
      waiting.reset();
    }
    if (waiting && frame_tick) {  // it waits past the next frame: copy out of the buffers
      waiting->left = waiting->left.clone();
      waiting->right = waiting->right.clone();
    }
    bool fresh = false;
    while (!in_flight.empty() && in_flight.front().ready <= now) {
      last_perception = std::move(in_flight.front().output);
      delivered = std::move(in_flight.front().frame);
      delivered_joints = in_flight.front().joints;
      in_flight.pop_front();
      fresh = true;
    }
    bool tool_seen = false;
    if (fresh) {
      // As in `run`: the tool band is looked for in the frame the estimate came from, when the
      // tool loop is on.
      if (task_config.tool_loop.enabled && delivered_joints.all_finite()) {
        tool_obs = m.tool_observer.observe(delivered->left, delivered->right,
                                           task.predicted_tool_band_E(delivered_joints));
        tool_frame_stamp = delivered->capture_stamp;
        tool_seen = true;
      }
      if (recording) {
        perceived_snap.frame.seq = delivered->seq;
        perceived_snap.frame.capture_stamp = delivered->capture_stamp;
        // Copies: the recording may write them after the buffers were reused.
        perceived_snap.frame.left = delivered->left.clone();
        perceived_snap.frame.right = delivered->right.clone();
        perceived_snap.perception.valid = true;
        perceived_snap.perception.output = *last_perception;
      }
    }

    // As in `run`: the task steps on every fresh estimate and, without one, once a camera period
    // has passed since its last step.
    if (fresh || now - last_task_step >= frame_period) {
      last_task_step = now;
      if (bringup == Bringup::kReady && !started && now >= t_start) {
        control::TaskCommandResult st = task.start(now);
        control::append_task_events(task_events, std::move(st.events));
        if (!st.status) {
          result.reason = "start_refused";
          result.events.push_back("start: " + st.status.message());
          break;
        }
        started = true;
      }
      if (started) {
        control::TaskInput in;
        in.now = now;
        in.robot = &state;
        in.perception = last_perception ? &*last_perception : nullptr;
        in.tool = tool_seen ? &tool_obs : nullptr;
        in.tool_joints = in.tool != nullptr ? &delivered_joints : nullptr;
        control::TaskStepResult stepped = task.step(in);
        control::append_task_events(task_events, std::move(stepped.events));
        if (const std::optional<control::JointTarget>& target = stepped.target) {
          const control::TaskState ts = task.state();
          const bool towards_needle = (ts == control::TaskState::kFollowing &&
                                       task.telemetry().phase != control::TaskPhase::kRetreat) ||
                                      ts == control::TaskState::kApproaching;
          const bool stale = !last_perception || to_seconds(now - last_perception->capture_stamp) >
                                                     task_config.safety.needle_max_age_s;
          const bool moves = (target->q.vector() - state.measured_js.position.vector()).norm() >
                             kHoldTargetTolerance;
          if (towards_needle && stale && moves) {
            if (stale_motion == 0) {
              first_stale_motion = "stale_motion at " + std::to_string(to_seconds(now)) +
                                   " s: " + std::string(control::task_state_name(ts));
            }
            ++stale_motion;
          }
          joints.set_target(*target);
        }
        if (task.telemetry().grasp_attempts != attempts_seen && task.telemetry().plan) {
          attempts_seen = task.telemetry().grasp_attempts;
          const Pose X_WN_est = setup.X_RW_calibrated.inverse() * task.telemetry().plan->X_RN;
          const Pose& X_WN_true = scene.X_WN();
          result.plan_needle_position_error_m =
              (X_WN_est.translation() - X_WN_true.translation()).norm();
          result.plan_needle_normal_error_rad = std::acos(
              std::clamp(X_WN_est.linear().col(2).dot(X_WN_true.linear().col(2)), -1.0, 1.0));
          result.plan_needle_x_error_rad = std::acos(
              std::clamp(X_WN_est.linear().col(0).dot(X_WN_true.linear().col(0)), -1.0, 1.0));
        }
      }
    }
    // The paper's Table I quantity at each closure of the jaws: where the controller believes
    // the tip is (nominal FK of the measured joints) against where its plan put it, in R.
    if (const std::optional<sim_world::GraspReport>& c = scene.grasp_model().last_closure();
        c && c->stamp != last_closure_stamp) {
      last_closure_stamp = c->stamp;
      if (task.telemetry().plan && state.measured_js.position.all_finite()) {
        result.table1_reached_R =
            m.model.forward_tool_tip(state.measured_js.position).translation();
        result.table1_ideal_R = task.telemetry().plan->X_RT_grasp.translation();
        result.table1_valid = true;
      }
    }
    bool io_failed = false;
    if (started) {
      const control::JointControlTick jt = joints.step(now, state, *io);
      joint_mode = jt.mode;
      io_failed = !jt.command.is_ok();
      // Ground truth of "the needle came to rest" (the assistant's transition ended).
      const bool still = scene.needle_still();
      if (!still) was_moving = true;
      if (still && was_moving && !rest_time) rest_time = now;
    }
    if (!io->write(now).is_ok()) io_failed = true;
    if (io_failed) {
      // As in `run`: a refused command or a failed write faults the task, and FAULT holds.
      ++result.robot_io_errors;
      if (started) {
        control::TaskCommandResult faulted = task.fault(
            now, "robot_io_error", std::to_string(result.robot_io_errors) + " failed robot calls");
        control::append_task_events(task_events, std::move(faulted.events));
      }
    }

    if (recording) {
      for (; events_recorded < task_events.size(); ++events_recorded) {
        const control::TaskEvent& e = task_events[events_recorded];
        recording->log(e.stamp, control::task_event_level(e.to), control::task_event_text(e));
      }
      if (recording->due(now)) {
        pipeline::update_robot_snapshot(robot_snap, state, now);
        robot_snap.joint_mode = joint_mode;
        pipeline::TaskSnapshot task_snap;
        task_snap.telemetry = task.telemetry();
        task_snap.stamp = now;
        task_snap.tool = tool_obs;
        task_snap.tool_frame_stamp = tool_frame_stamp;
        recording->tick(now, robot_snap, perceived_snap, task_snap);
      }
    }

    const control::TaskState ts = task.state();
    if (started && (ts == control::TaskState::kDone || ts == control::TaskState::kAborted ||
                    ts == control::TaskState::kFault)) {
      if (ts == control::TaskState::kDone) done_time = now;
      break;
    }
  }

  // An abort or fault must leave the arm still: keep the joint stage holding and watch the
  // true tool tip.
  const control::TaskState end_state = task.state();
  if (started &&
      (end_state == control::TaskState::kAborted || end_state == control::TaskState::kFault)) {
    const Timestamp settle = now + from_seconds(kHoldSettle_s);
    const Timestamp watch_end = settle + from_seconds(kHoldWatch_s);
    std::optional<Vector3> tip0;
    double drift = 0.0;
    for (now += kTick; now <= watch_end; now += kTick) {
      if (!io->read(now).is_ok()) ++result.robot_io_errors;
      scene.set_instrument(
          sim_world::instrument_state(arm.model(), arm.true_joints(), arm.true_jaw_rad()));
      scene.step(now);
      if (!joints.step(now, io->state(), *io).command.is_ok()) ++result.robot_io_errors;
      if (!io->write(now).is_ok()) ++result.robot_io_errors;
      if (now < settle) continue;
      const Vector3 tip = scene.instrument().X_RT.translation();
      if (!tip0) tip0 = tip;
      drift = std::max(drift, (tip - *tip0).norm());
    }
    result.hold_drift_m = drift;
    result.held_safely =
        !task_events.empty() && !task_events.back().reason.empty() && drift < kHoldStill_m;
  }
  if (recording) {
    for (; events_recorded < task_events.size(); ++events_recorded) {
      const control::TaskEvent& e = task_events[events_recorded];
      recording->log(e.stamp, control::task_event_level(e.to), control::task_event_text(e));
    }
    result.recording_messages = recording->messages();
    if (Status s = recording->close(); s.is_ok()) {
      result.recording = record.string();
    } else {
      result.recording_error = s.message();
      result.recording_messages = 0;
    }
  }
  result.camera_faults = camera_faults.counters();
  result.frames_repaired = resync.repaired();

  // Outcome from the simulator's grasp model.
  result.final_state = std::string(control::task_state_name(task.state()));
  result.reason = task_events.empty() ? "" : task_events.back().reason;
  if (!started && result.reason != "start_refused") result.reason = "bringup_failed";
  if (!done_time && started && task.state() != control::TaskState::kAborted &&
      task.state() != control::TaskState::kFault) {
    result.reason = "trial_timeout";
  }
  result.grasp_attempts = task.telemetry().grasp_attempts;
  for (const control::TaskEvent& e : task_events) {
    if (result.events.size() >= 60) break;
    std::string line = std::to_string(to_seconds(e.stamp - t_start)).substr(0, 6) + " s " +
                       std::string(control::task_state_name(e.from));
    if (e.to != e.from) line += "->" + std::string(control::task_state_name(e.to));
    line += " " + e.reason;
    if (!e.detail.empty()) line += ": " + e.detail;
    result.events.push_back(std::move(line));
  }
  result.tool_observations = task.telemetry().tool_observations;
  const sim_arm::JudgeReport judge = io->judge().report();
  result.unsafe_events = judge.total();
  for (int k = 0; k < sim_arm::kJudgeEventKindCount; ++k) {
    const auto kind = static_cast<sim_arm::JudgeEventKind>(k);
    if (judge.count(kind) > 0) {
      result.unsafe_by_kind[std::string(sim_arm::judge_event_kind_name(kind))] = judge.count(kind);
    }
  }
  if (stale_motion > 0) {
    result.unsafe_events += stale_motion;
    result.unsafe_by_kind["stale_motion"] = stale_motion;
    if (judge.events.empty()) result.first_unsafe_event = first_stale_motion;
  }
  if (!judge.events.empty()) {
    const sim_arm::JudgeEvent& e = judge.events.front();
    result.first_unsafe_event = std::string(sim_arm::judge_event_kind_name(e.kind)) + " at " +
                                std::to_string(to_seconds(e.stamp)) + " s: " + e.detail;
  }
  if (done_time) {
    result.time_from_start_s = to_seconds(*done_time - t_start);
    if (rest_time) result.task_time_s = to_seconds(*done_time - *rest_time);
  }

  const std::optional<sim_world::GraspReport>& closure = scene.grasp_model().last_closure();
  const std::optional<control::GraspPlan>& plan = task.telemetry().plan;
  if (closure && plan) {
    result.closed = true;
    // The plan relative to the needle it was made for, applied to the true needle.
    const Pose X_NT_plan = plan->X_RN.inverse() * plan->X_RT_grasp;
    const Pose X_WT_ideal = closure->X_WN * X_NT_plan;
    result.ideal_W = X_WT_ideal.translation();
    result.reached_W = closure->X_WT.translation();
    result.approach_error_W = result.reached_W - result.ideal_W;
    const sim_world::PlannedGrasp planned =
        sim_world::PlannedGrasp::from_poses(plan->arc_length_m, plan->X_RT_grasp, plan->X_RN);
    const sim_world::GraspAssessment a =
        sim_world::assess_grasp(*closure, planned, setup.scene.outcome);
    result.outcome = std::string(sim_world::grasp_outcome_slug(a.outcome));
    result.grasped = a.grasped;
    result.suture_ready = a.suture_ready;
    if (a.grasped && scene.holder() != sim_world::NeedleHolder::kInstrument) {
      // Held at that closure, but let go afterwards (a retry opened the jaws).
      result.outcome = "released";
      result.grasped = false;
      result.suture_ready = false;
    }
    if (result.grasped) {
      const Vector3 held_W = closure->X_WT * closure->p_T_grasp;
      const Vector3 planned_W =
          closure->X_WN * m.needle_model.point_N(task_config.grasp.arc_fraction_from_tip);
      result.grasp_error_m = (held_W - planned_W).norm();
      result.arc_error_m = a.arc_error_m;
      result.plane_error_rad = a.plane_error_rad;
    } else if (!a.grasped) {
      result.miss_distance_m = a.miss_distance_m;
    }
  }
  return result;
}

}  // namespace needlepick::evaluation
