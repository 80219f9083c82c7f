// What a front end (the server) sees of the controller: commands in, replies and events out,
// and the newest snapshots of every stage, all trivially cheap to read and never blocking the
// stages. The real-time runner implements it; a front end written against this interface
// reaches no stage and no thread, and can be tested against a fake.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "control/joint_controller.h"
#include "control/task_controller.h"
#include "core/frames.h"
#include "core/status.h"
#include "core/time.h"
#include "kinematics/psm_model.h"
#include "pipeline/thread_timing.h"
#include "robot_io/robot_io.h"
#include "vision/needle_model.h"
#include "vision/perception.h"
#include "vision/stereo_rig.h"
#include "vision/tool_marker_observer.h"

namespace needlepick::pipeline {

/// Robot state as a trivially copyable snapshot (copying a RobotState could allocate).
struct RobotSnapshot {
  OperatingState state = OperatingState::kDisabled;
  bool is_homed = false;
  bool is_busy = false;
  std::array<char, 64> sub_state{};
  JointPositions measured;
  JointPositions setpoint;
  double jaw_measured_rad = 0.0;
  double jaw_setpoint_rad = 0.0;
  bool stale = true;
  Timestamp stamp{0};
  std::uint64_t seq = 0;
  /// The joint stage's mode this tick.
  control::JointControlMode joint_mode = control::JointControlMode::kIdle;
  /// The backend's link counters (staleness episodes, rejected, duplicated, reordered items).
  RobotIoCounters link;
  /// RobotState::link_problem ("" when none): why the backend will not let the arm move.
  std::array<char, 512> link_problem{};
  bool link_problem_is_config = false;
  /// Failed RobotIo calls of the control thread so far: read() (stale or unusable state: the
  /// joint stage commands nothing and the task holds), write() and refused servo commands (the
  /// task faults and the arm is held) and state commands (enable, home, …; bring-up repeats
  /// them).
  std::uint64_t read_errors = 0, write_errors = 0, command_errors = 0;
  RobotState to_state() const;
};
/// Copies `state` measured at `now` into `snap` (everything but the joint mode and the counters,
/// which the caller keeps). Never allocates.
void update_robot_snapshot(RobotSnapshot& snap, const RobotState& state, Timestamp now);

/// What the estimation thread produced for one frame, without the images.
struct PerceptionSnapshot {
  bool valid = false;
  PerceptionOutput output;
};

struct FrameSnapshot {
  std::uint64_t seq = 0;
  Timestamp capture_stamp{0};
  cv::Mat left, right;
};

/// A frame with the perception made from it (estimation thread): an image, its overlays and the
/// needle pose with one capture stamp, so that a viewer pairs them (Foxglove pairs by stamp).
struct PerceivedSnapshot {
  FrameSnapshot frame;
  PerceptionSnapshot perception;
};

/// The camera as the pipeline saw it: the source's own counters (capture thread) and what the
/// frame check and the stereo re-pairing refused (tracking thread). Trivially copyable.
struct CameraSnapshot {
  /// Pairs the source delivered, and its refusals (see StereoSourceStats).
  std::uint64_t pairs = 0;
  std::uint64_t unpaired = 0, out_of_sync = 0, bad_frames = 0;
  /// `next()` calls that gave no pair (dropped frames, decoding errors, refusals above).
  std::uint64_t source_errors = 0;
  /// The source can deliver nothing more (end of a file or of an image folder, device gone).
  bool exhausted = false;
  /// Left minus right source stamp of the last pair delivered. Unit: s.
  double last_skew_s = 0.0;
  std::array<char, 160> last_source_error{};
};
struct FrameChecksSnapshot {
  /// Pairs that reached the tracker, and those refused before it: no pair with matching
  /// stamps after re-pairing, a frozen camera, eyes out of sync, wrong size or type.
  std::uint64_t checked = 0;
  std::uint64_t refused_unpaired = 0, refused_frozen = 0, refused_skew = 0, refused_format = 0;
  /// Pairs the re-pairing put back together after one eye lagged.
  std::uint64_t repaired = 0;
  std::array<char, 160> last_refusal{};
};

struct TaskSnapshot {
  control::TaskTelemetry telemetry;
  Timestamp stamp{0};
  /// The tool band as observed in the frame captured at `tool_frame_stamp` (0: not looked for
  /// in this step).
  ToolMarkerObservation tool;
  Timestamp tool_frame_stamp{0};
};

enum class ThreadId { kCapture, kTracking, kEstimation, kTask, kControl };
inline constexpr std::size_t kThreadCount = 5;
const char* thread_name(ThreadId id);

struct PipelineTiming {
  std::array<TimingStats, kThreadCount> threads{};
  std::uint64_t frame_drops = 0, tracked_drops = 0, perception_drops = 0, event_drops = 0;
  std::size_t frame_depth = 0, tracked_depth = 0, perception_depth = 0;
  double glass_to_servo_median_s = 0.0;
  double glass_to_servo_p99_s = 0.0;
  std::uint64_t glass_to_servo_count = 0;
};

/// Commands from the server to the task thread.
enum class CommandKind { kStartGrasp, kAbort, kReset, kHome, kEnable, kDisable };
struct Command {
  std::uint64_t id = 0;
  CommandKind kind = CommandKind::kAbort;
};
struct CommandReply {
  std::uint64_t id = 0;
  Status status;
  std::string state_after;
};

struct RuntimeEvent {
  Timestamp stamp{0};
  std::string type;  // "task_state", "task_finished", "log"
  std::string from, to, reason, detail;
  std::string level;  // "info", "warning" (to ABORTED) or "error" (to FAULT)
};

class ControllerPort {
 public:
  virtual ~ControllerPort() = default;

  // --- one front-end thread ---
  /// Queues a command for the task thread; false when the queue is full. Never blocks.
  virtual bool post(const Command& command) = 0;
  virtual std::optional<CommandReply> poll_reply() = 0;
  virtual std::optional<RuntimeEvent> poll_event() = 0;
  /// Newest values (each has this single reader).
  virtual const RobotSnapshot& robot() = 0;
  virtual const PerceptionSnapshot& perception() = 0;
  virtual const TaskSnapshot& task() = 0;
  virtual const FrameSnapshot& frame() = 0;
  virtual const PerceivedSnapshot& perceived() = 0;
  virtual const CameraSnapshot& camera() = 0;
  virtual const FrameChecksSnapshot& frame_checks() = 0;
  virtual PipelineTiming timing() = 0;

  // --- fixed for the controller's life; any thread ---
  virtual const PsmModel& model() const = 0;
  virtual const NeedleModel& needle_model() const = 0;
  virtual const Pose& X_RE() const = 0;
  virtual const Pose& X_RW() const = 0;
  virtual const StereoRig& rig() const = 0;
  virtual std::string_view backend() const = 0;
  /// The workspace boards in R when known (for the 3D view).
  virtual const std::vector<std::array<Vector3, 4>>& planes_R() const = 0;
};

}  // namespace needlepick::pipeline
