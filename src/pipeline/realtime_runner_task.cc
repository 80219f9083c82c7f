// RealtimeRunner's task thread: commands, the robot link's write faults, one task step per fresh
// perception frame (or idle period), and the task's events. The other threads are in
// realtime_runner.cc.
#include <chrono>
#include <thread>

#include "pipeline/realtime_runner.h"

namespace needlepick::pipeline {
namespace {

/// Polling period of the task thread (commands, perception, events).
constexpr auto kIdleSleep = std::chrono::microseconds(200);

/// The task's answer to a command: its events are this round's, its status the reply's.
Status take_status(control::TaskEvents& ev, control::TaskCommandResult r) {
  control::append_task_events(ev, std::move(r.events));
  return std::move(r.status);
}

}  // namespace

void RealtimeRunner::task_loop() {
  ThreadTiming timing(0.0);
  std::optional<PerceivedFrame> latest;
  Timestamp last_step{0};
  control::TaskEvents ev;  // this round's task events
  control::TaskState last_state = task_.state();
  RobotSnapshot robot_snap;
  // Heap-held: 28 KiB of samples is better kept off the thread's stack.
  const auto joint_history_storage = std::make_unique<control::JointHistory>();
  control::JointHistory& joint_history = *joint_history_storage;
  std::uint64_t write_errors_seen = 0;
  const Duration idle_step = from_seconds(config_.task_idle_step_s);
  while (!stop_.load(std::memory_order_relaxed)) {
    const Timestamp now = monotonic_now();
    robot_snap = robot_for_task_.read();
    const RobotState robot = robot_snap.to_state();
    if (!robot_snap.stale) joint_history.add(robot_snap.stamp, robot_snap.measured);

    ev.clear();
    while (const std::optional<Command> c = commands_.try_pop()) {
      replies_.try_push(answer_command(*c, robot, now, ev));
    }

    // A write the backend failed while the task moves the arm: FAULT (the joint stage then
    // holds). Reads that fail make the state stale, and the task holds on that by itself.
    if (robot_snap.write_errors > write_errors_seen) {
      write_errors_seen = robot_snap.write_errors;
      (void)take_status(ev, task_.fault(now, "robot_io_error",
                                        std::to_string(write_errors_seen) +
                                            " failed commands or writes to the robot"));
    }

    // Newest perception output (older ones are dropped: the newest wins).
    bool fresh = false;
    while (std::optional<PerceivedFrame> p = perceived_.try_pop()) {
      latest = std::move(p);
      fresh = true;
    }
    if (fresh || now - last_step >= idle_step) {
      timing.begin(now);
      last_step = now;
      step_task(now, robot, latest, fresh, joint_history, ev);
      timing.end(monotonic_now());
      publish_timing(ThreadId::kTask, timing.stats());
    }
    emit_task_events(ev, now, last_state);
    std::this_thread::sleep_for(kIdleSleep);
  }
}

CommandReply RealtimeRunner::answer_command(const Command& c, const RobotState& robot,
                                            Timestamp now, control::TaskEvents& ev) {
  CommandReply reply;
  reply.id = c.id;
  reply.status = command_status(c, robot, now, ev);
  reply.state_after = std::string(control::task_state_name(task_.state()));
  return reply;
}

Status RealtimeRunner::command_status(const Command& c, const RobotState& robot, Timestamp now,
                                      control::TaskEvents& ev) {
  switch (c.kind) {
    case CommandKind::kStartGrasp:
      if (!config_.start_grasp_refusal.empty()) {
        return Status(StatusCode::kUnsafe, config_.start_grasp_refusal);
      }
      if (robot.stale || robot.operating_state.state != OperatingState::kEnabled ||
          !robot.operating_state.is_homed) {
        return Status(StatusCode::kUnsafe, "start_grasp refused: the arm is not enabled and homed");
      }
      return take_status(ev, task_.start(now));
    case CommandKind::kAbort:
      return take_status(ev, task_.abort(now, "abort"));
    case CommandKind::kReset: {
      Status status = take_status(ev, task_.reset(now));
      if (status.is_ok() && config_.on_task_reset) config_.on_task_reset();
      return status;
    }
    case CommandKind::kHome:
    case CommandKind::kEnable:
    case CommandKind::kDisable:
      return arm_command_status(c.kind, now, ev);
  }
  return Status();
}

Status RealtimeRunner::arm_command_status(CommandKind kind, Timestamp now,
                                          control::TaskEvents& ev) {
  const control::TaskState s = task_.state();
  const bool moving = s == control::TaskState::kFollowing ||
                      s == control::TaskState::kApproaching || s == control::TaskState::kGrasping ||
                      s == control::TaskState::kReturning;
  if (moving && kind != CommandKind::kDisable) {
    return Status(
        StatusCode::kUnsafe,
        "refused while the task is " + std::string(control::task_state_name(s)) + " (abort first)");
  }
  if (moving) (void)take_status(ev, task_.abort(now, "disable"));
  const StateCommand sc = kind == CommandKind::kHome     ? StateCommand::kHome
                          : kind == CommandKind::kEnable ? StateCommand::kEnable
                                                         : StateCommand::kDisable;
  // A backend that cannot send it at all (the dvrk backend without a system streamer) says so
  // here, so that the caller learns it instead of waiting.
  if (Status supported = robot_->state_command_supported(sc); !supported) return supported;
  return state_commands_.try_push(sc)
             ? Status::ok()
             : Status(StatusCode::kUnavailable, "robot command queue full");
}

void RealtimeRunner::step_task(Timestamp now, const RobotState& robot,
                               const std::optional<PerceivedFrame>& latest, bool fresh,
                               const control::JointHistory& joint_history,
                               control::TaskEvents& ev) {
  ToolMarkerObservation tool;
  Timestamp tool_frame_stamp{0};
  // Where the arm was when the frame was captured: the band is predicted and compared there.
  std::optional<JointPositions> tool_joints;
  if (fresh && task_config_.tool_loop.enabled) {
    tool_joints = joint_history.at(latest->frame.capture_stamp);
  }
  if (tool_joints) {
    tool = tool_observer_.observe(latest->frame.left, latest->frame.right,
                                  task_.predicted_tool_band_E(*tool_joints));
    tool_frame_stamp = latest->frame.capture_stamp;
  }
  control::TaskInput in;
  in.now = now;
  in.robot = &robot;
  in.perception = latest ? &latest->output : nullptr;
  in.tool = tool_joints ? &tool : nullptr;
  in.tool_joints = tool_joints ? &*tool_joints : nullptr;
  control::TaskStepResult stepped = task_.step(in);
  control::append_task_events(ev, std::move(stepped.events));
  if (std::optional<control::JointTarget>& target = stepped.target) {
    // Only a step on a fresh frame is a glass-to-servo path (an idle step reuses an old one).
    target->source_stamp = fresh ? latest->output.capture_stamp : Timestamp{0};
    target_.write(*target);
  }
  TaskSnapshot snap;
  snap.telemetry = task_.telemetry();
  snap.stamp = now;
  snap.tool = tool;
  snap.tool_frame_stamp = tool_frame_stamp;
  task_for_server_.write(snap);
}

void RealtimeRunner::emit_task_events(const control::TaskEvents& ev, Timestamp now,
                                      control::TaskState& last_state) {
  for (const control::TaskEvent& e : ev) {
    RuntimeEvent r;
    r.stamp = e.stamp;
    r.type = e.from != e.to ? "task_state" : "log";
    r.from = std::string(control::task_state_name(e.from));
    r.to = std::string(control::task_state_name(e.to));
    r.reason = e.reason;
    r.detail = e.detail;
    r.level = control::task_event_level(e.to);
    emit(std::move(r));
  }
  if (task_.state() == last_state) return;
  const control::TaskState s = task_.state();
  if (s == control::TaskState::kDone || s == control::TaskState::kAborted ||
      s == control::TaskState::kFault) {
    RuntimeEvent r;
    r.stamp = now;
    r.type = "task_finished";
    r.level = control::task_event_level(s);
    r.to = std::string(control::task_state_name(s));
    r.reason = ev.empty() ? "" : ev.back().reason;
    r.detail = s == control::TaskState::kDone ? "grasped"
               : s == control::TaskState::kAborted
                   ? (r.reason == "grasp_failed" ? "missed" : "aborted")
                   : "failed";
    emit(std::move(r));
  }
  last_state = s;
}

}  // namespace needlepick::pipeline
