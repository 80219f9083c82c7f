// The real-time pipeline: one thread per stage, lock-free hand-offs.
//
//   capture (camera rate) ──SpscQueue<frame>──▶ tracking ──SpscQueue──▶ estimation
//   (frame check, re-pairing on the tracking thread)                    │ SpscQueue
//        │ LatestValue                                                  ▼
//   control (1 kHz, absolute deadlines) ◀──LatestValue<JointTarget>── task (PBVS, FSM)
//        │ RobotIo read/write                                          ▲ commands (SpscQueue)
//        └──LatestValue<RobotSnapshot>──▶ task, server                 │ replies, events
//                                                                 server (io thread)
//
// The control thread never locks, allocates, logs or touches the network in its steady state
// (tested by counting allocations). Each queue is single-producer/single-consumer; each
// LatestValue has one writer and one reader. The server reads telemetry only through
// `Telemetry` (latest values it polls) and talks to the task thread through `post()`/`poll()`.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "control/joint_controller.h"
#include "control/joint_history.h"
#include "control/task_controller.h"
#include "core/latest_value.h"
#include "core/spsc_queue.h"
#include "core/time.h"
#include "kinematics/psm_model.h"
#include "pipeline/controller_port.h"
#include "pipeline/rt_thread.h"
#include "pipeline/thread_timing.h"
#include "robot_io/robot_io.h"
#include "vision/frame_check.h"
#include "vision/marker_tracker.h"
#include "vision/needle_estimator.h"
#include "vision/stereo_resync.h"
#include "vision/stereo_source.h"
#include "vision/tool_marker_observer.h"
#include "vision/triangulator.h"
#include "vision/vision_config.h"

namespace needlepick::pipeline {

struct PipelineConfig {
  double control_rate_hz = 1000.0;
  /// Largest time without a new perception output before the task is stepped anyway (so that
  /// it sees the needle go stale and holds). Unit: s.
  double task_idle_step_s = 0.04;
  RealtimeOptions control_realtime;
  bool lock_memory = false;
  /// Enable and home the arm at start (unless it is found in FAULT or PAUSED: left so).
  bool auto_enable = true;
  /// Called by the control thread at the end of every tick with the tick index (tests use it
  /// to count that thread's allocations). Must not block or allocate.
  std::function<void(std::uint64_t)> on_control_tick;
  /// Called by the control thread after each read of the robot with its state (the simulated
  /// camera's instrument follows the arm through it). Must not block or allocate.
  std::function<void(const RobotState&)> on_robot_state;
  /// Called by the task thread after an accepted `reset` (the simulated camera starts a fresh
  /// scene). Must not block.
  std::function<void()> on_task_reset;
  /// The workspace boards in R as quads, for the 3D view (empty: none known).
  std::vector<std::array<Vector3, 4>> planes_R;
  /// Non-empty: `start_grasp` is refused for safety with this reason (a real camera in front
  /// of the simulated robot: the needle it sees is not in the arm's world).
  std::string start_grasp_refusal;
  /// The tracking thread's re-pairing of the eyes by their source stamps.
  StereoResyncConfig resync;
};

class RealtimeRunner final : public ControllerPort {
 public:
  /// Throws std::invalid_argument for inconsistent parts (no robot, no camera, a camera whose
  /// image size is not the calibration's).
  RealtimeRunner(PipelineConfig config, std::unique_ptr<RobotIo> robot, PsmModel model,
                 StereoRig calibrated_rig, VisionConfig vision, control::TaskConfig task, Pose X_RE,
                 Pose X_RW, std::unique_ptr<StereoSource> source);
  ~RealtimeRunner();
  RealtimeRunner(const RealtimeRunner&) = delete;
  RealtimeRunner& operator=(const RealtimeRunner&) = delete;

  /// Configures and activates the robot backend, then starts the threads; returns warnings
  /// (real-time settings refused, …). Throws std::runtime_error, starting nothing, when the
  /// backend fails to configure or activate.
  std::vector<std::string> start();
  /// Holds the robot, stops and joins every thread. Idempotent.
  void stop();
  bool running() const { return running_.load(); }

  // --- server side (one thread) ---
  /// Queues a command for the task thread; false when the queue is full.
  bool post(const Command& command) override { return commands_.try_push(command); }
  std::optional<CommandReply> poll_reply() override { return replies_.try_pop(); }
  std::optional<RuntimeEvent> poll_event() override { return events_.try_pop(); }
  /// Newest values (each has this single reader).
  const RobotSnapshot& robot() override { return robot_for_server_.read(); }
  const PerceptionSnapshot& perception() override { return perception_for_server_.read(); }
  const TaskSnapshot& task() override { return task_for_server_.read(); }
  const FrameSnapshot& frame() override { return frame_for_server_.read(); }
  const PerceivedSnapshot& perceived() override { return perceived_for_server_.read(); }
  const CameraSnapshot& camera() override { return camera_for_server_.read(); }
  const FrameChecksSnapshot& frame_checks() override { return checks_for_server_.read(); }
  PipelineTiming timing() override;

  const PsmModel& model() const override { return model_; }
  const NeedleModel& needle_model() const override { return needle_model_; }
  const Pose& X_RE() const override { return X_RE_; }
  const Pose& X_RW() const override { return X_RW_; }
  const StereoRig& rig() const override { return rig_; }
  std::string_view backend() const override { return backend_; }
  /// `enable`/`home` commands the bring-up repeated because the arm had not answered (lost on
  /// the link).
  /// The backend, for its configuration-only queries (state_command_supported); any thread.
  const RobotIo& robot_io() const { return *robot_; }
  int bringup_retries() const { return bringup_retries_.load(std::memory_order_relaxed); }
  /// The arm was in FAULT (or PAUSED) when the control thread first saw it, so it was left so
  /// (never enabled and homed behind the operator's back).
  bool bringup_found_fault() const { return bringup_found_fault_.load(std::memory_order_relaxed); }
  /// The workspace boards in R when known (for the 3D view).
  const std::vector<std::array<Vector3, 4>>& planes_R() const override { return config_.planes_R; }

 private:
  struct TrackedFrame {
    FrameSnapshot frame;
    StereoObservation observation;
  };
  struct PerceivedFrame {
    FrameSnapshot frame;
    PerceptionOutput output;
  };

  void capture_loop();
  void tracking_loop();
  void estimation_loop();
  /// The task thread (realtime_runner_task.cc) and its steps.
  void task_loop();
  /// Answers one operator command: the reply with its status and the task state after it.
  CommandReply answer_command(const Command& c, const RobotState& robot, Timestamp now,
                              control::TaskEvents& ev);
  /// A command's status: the task's answer, or why it was refused or could not be queued.
  Status command_status(const Command& c, const RobotState& robot, Timestamp now,
                        control::TaskEvents& ev);
  /// Home, enable or disable: refused while the task moves the arm (disable aborts it first),
  /// else queued for the control thread.
  Status arm_command_status(CommandKind kind, Timestamp now, control::TaskEvents& ev);
  /// One task step on the newest perception (and, on a fresh frame, the tool band seen where
  /// the arm was at capture); writes the joint target and the server's task snapshot.
  void step_task(Timestamp now, const RobotState& robot,
                 const std::optional<PerceivedFrame>& latest, bool fresh,
                 const control::JointHistory& joint_history, control::TaskEvents& ev);
  /// This round's task events as runtime events, and task_finished when the task ends.
  void emit_task_events(const control::TaskEvents& ev, Timestamp now,
                        control::TaskState& last_state);
  void control_loop();
  void publish_timing(ThreadId id, const TimingStats& s);
  void emit(RuntimeEvent e);

  PipelineConfig config_;
  std::unique_ptr<RobotIo> robot_;
  std::string backend_;
  PsmModel model_;
  StereoRig rig_;
  VisionConfig vision_;
  NeedleModel needle_model_;
  control::TaskConfig task_config_;
  Pose X_RE_, X_RW_;
  std::unique_ptr<StereoSource> source_;

  // Stages.
  StereoResync resync_;
  FrameCheck frame_check_;
  Triangulator tracker_triangulator_;
  MarkerTracker tracker_;
  Triangulator triangulator_;
  NeedleEstimator estimator_;
  Triangulator tool_triangulator_;  // the task thread's own (triangulators keep buffers)
  ToolMarkerObserver tool_observer_;
  control::TaskController task_;
  control::JointController joints_;

  // Hand-offs.
  /// Wake-ups of the consumers (C++20 atomic wait/notify, a futex: no lock, no polling).
  static void signal(std::atomic<std::uint32_t>& s) {
    s.fetch_add(1, std::memory_order_release);
    s.notify_all();
  }
  std::atomic<std::uint32_t> frames_signal_{0}, tracked_signal_{0}, perceived_signal_{0};
  SpscQueue<StereoFrame> frames_{2};
  SpscQueue<TrackedFrame> tracked_{2};
  SpscQueue<PerceivedFrame> perceived_{2};
  SpscQueue<Command> commands_{64};
  SpscQueue<CommandReply> replies_{64};
  SpscQueue<RuntimeEvent> events_{1024};
  SpscQueue<StateCommand> state_commands_{16};
  LatestValue<control::JointTarget> target_;
  LatestValue<RobotSnapshot> robot_for_task_;
  LatestValue<RobotSnapshot> robot_for_server_;
  LatestValue<PerceptionSnapshot> perception_for_server_;
  LatestValue<TaskSnapshot> task_for_server_;
  LatestValue<FrameSnapshot> frame_for_server_;
  LatestValue<PerceivedSnapshot> perceived_for_server_;
  LatestValue<CameraSnapshot> camera_for_server_;
  LatestValue<FrameChecksSnapshot> checks_for_server_;
  std::array<std::unique_ptr<LatestValue<TimingStats>>, kThreadCount> timing_;
  // Written by the control thread, read by timing() (atomics: a torn pair is harmless).
  std::atomic<double> g2s_median_s_{0.0}, g2s_p99_s_{0.0};
  std::atomic<std::uint64_t> g2s_count_{0};
  std::atomic<int> bringup_retries_{0};  // written by the control thread
  std::atomic<bool> bringup_found_fault_{false};

  std::atomic<bool> running_{false};
  std::atomic<bool> stop_{false};
  std::vector<std::thread> threads_;
  std::mutex warnings_mutex_;  // the control thread reports refused real-time settings once
  std::vector<std::string> warnings_;
};

}  // namespace needlepick::pipeline
