// The robot IO seam: one interface in CRTK vocabulary (as dVRK 2.x), with
// backends chosen by config — `sim` (the simulated dVRK in process) and `dvrk` (a client of
// sawSocketStreamer over UDP). Modelled on ros2_control's hardware interface: a lifecycle
// (configure / activate / deactivate) and a cyclic read(now) / write(now) that return a status and
// never throw or block. Commands are latched by the servo_*/move_*/hold/state_command calls and
// take effect at the next write(now); state is refreshed by read(now).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "core/frames.h"
#include "core/joints.h"
#include "core/status.h"
#include "core/time.h"

namespace needlepick {

/// CRTK `operating_state.state`. kUndefined is what a dVRK arm reports before it is configured
/// (cisst's prmOperatingState::UNDEFINED): never ready.
enum class OperatingState { kDisabled, kEnabled, kPaused, kFault, kUndefined };
std::string_view operating_state_name(OperatingState s);  // "DISABLED", "ENABLED", ...
/// Parses "UNDEFINED" / "DISABLED" / "ENABLED" / "PAUSED" / "FAULT".
Result<OperatingState> parse_operating_state(std::string_view name);

/// CRTK `state_command` values.
enum class StateCommand { kEnable, kDisable, kHome, kUnhome, kPause, kResume };
std::string_view state_command_name(StateCommand c);  // "enable", "disable", ...
Result<StateCommand> parse_state_command(std::string_view name);

/// CRTK `operating_state`.
struct OperatingStateReport {
  OperatingState state = OperatingState::kDisabled;
  bool is_homed = false;
  bool is_busy = false;
  /// The arm's internal state, as the dVRK's `SubState` ("DISABLED", "POWERING", "ENABLED",
  /// "HOMING", "HOMED", "FAULT", …); the simulated arm puts its fault reason here
  /// ("watchdog", "tracking error on pitch").
  std::string sub_state;
};

/// CRTK joint state (`measured_js`, `setpoint_js`). Positions rad/m, velocities rad/s and m/s,
/// efforts N·m and N.
struct JointState {
  JointPositions position;
  JointVelocities velocity;
  JointEfforts effort;
  /// Time of the sample on the robot's clock (seconds in dVRK's JSON).
  Timestamp stamp{0};
  bool valid = false;
};

/// CRTK jaw state (`jaw/measured_js`, `jaw/setpoint_js`): rad, rad/s, N·m.
struct JawState {
  double position_rad = 0.0;
  double velocity_rad_s = 0.0;
  double effort_nm = 0.0;
  Timestamp stamp{0};
  bool valid = false;
};

/// CRTK Cartesian pose (`measured_cp`, `setpoint_cp`): frame K in R, as dVRK's local/*_cp.
struct CartesianState {
  Pose X_RK = Pose::Identity();
  Timestamp stamp{0};
  bool valid = false;
};

/// Everything a backend knows about the arm after its last read().
struct RobotState {
  OperatingStateReport operating_state;
  /// False until the backend has the arm's operating state (the dvrk backend: until an
  /// operating_state item arrived; other items may come first): before that, operating_state
  /// is only the default, not what the arm says.
  bool operating_state_received = false;
  JointState measured_js;
  JointState setpoint_js;
  CartesianState measured_cp;
  CartesianState setpoint_cp;
  JawState jaw_measured_js;
  JawState jaw_setpoint_js;
  /// Local time (caller's clock) at which fresh state last arrived from the robot.
  Timestamp last_update{0};
  /// True when no state arrived for longer than the backend's staleness limit: the robot is
  /// silent and nothing above may act on this state.
  bool stale = true;
  /// Increases by one each read() that brought new state.
  std::uint64_t seq = 0;
  /// Why the backend will not let the arm move although it may hear it ("" when nothing is
  /// wrong with the link): a streamer that does not send an item needlepick needs, an invalid
  /// measured_js, an unsupported tool, an UNDEFINED or unknown operating state. Motion commands
  /// are refused while it is set.
  std::string link_problem;
  /// link_problem is one of configuration (an item the streamer does not send, an unsupported
  /// tool, an UNDEFINED state), not a state the arm passes through (not powered yet).
  bool link_problem_is_config = false;
};

/// Counters every backend keeps, reported as telemetry and in test figures.
struct RobotIoCounters {
  std::uint64_t reads = 0;
  std::uint64_t writes = 0;
  std::uint64_t commands_sent = 0;
  std::uint64_t messages_received = 0;
  std::uint64_t messages_rejected = 0;  // malformed, oversized, wrong length, non-finite
  std::uint64_t stale_transitions = 0;
  /// State items ignored because one of the same kind with the same robot timestamp was
  /// applied (duplicated datagrams), or a newer one was (reordered datagrams). Backends that
  /// cannot see duplication or reordering keep 0.
  std::uint64_t duplicates = 0;
  std::uint64_t out_of_order = 0;
};

class RobotIo {
 public:
  virtual ~RobotIo() = default;

  /// Lifecycle. configure() acquires resources (sockets, the simulated arm); activate() starts
  /// exchanging data; deactivate() sends `hold` and stops. Each returns a status, never throws.
  virtual Status configure() = 0;
  virtual Status activate() = 0;
  virtual Status deactivate() = 0;

  /// Cyclic: refresh state() from the robot up to `now` (caller's clock). Never blocks.
  virtual Status read(Timestamp now) = 0;
  /// Cyclic: send the latched commands. Never blocks.
  virtual Status write(Timestamp now) = 0;

  virtual const RobotState& state() const = 0;
  virtual RobotIoCounters counters() const = 0;

  /// Commands, latched until the next write(). Invalid input (NaN, wrong state) is refused with
  /// a status and changes nothing.
  virtual Status state_command(StateCommand command) = 0;
  /// Joint position setpoint for the servo loop (dVRK `servo_jp`).
  virtual Status servo_jp(const JointPositions& goal) = 0;
  /// Jaw position setpoint (dVRK `jaw/servo_jp`), rad.
  virtual Status jaw_servo_jp(double goal_rad) = 0;
  /// Trajectory to a joint goal within the dVRK velocity/acceleration limits (`move_jp`).
  virtual Status move_jp(const JointPositions& goal) = 0;
  /// Stop and hold the current position (dVRK `hold`).
  virtual Status hold() = 0;

  /// Whether this backend can send `command` at all (not whether the arm's state allows it):
  /// the `dvrk` backend powers and homes only through the system streamer, when one is
  /// configured. Depends on configuration only, so any thread may call it. Default: yes.
  virtual Status state_command_supported(StateCommand command) const {
    (void)command;
    return Status::ok();
  }

  /// Backend name as in config: "sim" or "dvrk".
  virtual std::string_view backend() const = 0;
};

}  // namespace needlepick
