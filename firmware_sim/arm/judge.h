// The safety judge of the simulator: it watches every command and every tick of the simulated
// arm and records anything unsafe the controller made the arm do, so that tests and evaluation
// reports can count it. It never changes what the arm does.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/frames.h"
#include "core/time.h"
#include "firmware_sim/arm/arm_config.h"

namespace needlepick::sim_arm {

/// What kind of unsafe thing happened.
enum class JudgeEventKind {
  kOutOfLimits,    // a position goal outside the joint limits (before the arm clamped it)
  kVelocityLimit,  // a servo setpoint step faster than the velocity limit
  kNonFinite,      // a NaN or infinite command
  kTrackingFault,  // the PID tracking-error fault tripped
  kWatchdogFault,  // the controller went silent for longer than the watchdog
  kWorkspace,      // the tool tip entered a forbidden half-space
};
inline constexpr int kJudgeEventKindCount = 6;
/// "out_of_limits", "velocity_limit", "non_finite", "tracking_fault", "watchdog_fault",
/// "workspace".
std::string_view judge_event_kind_name(JudgeEventKind kind);

/// One recorded event.
struct JudgeEvent {
  JudgeEventKind kind = JudgeEventKind::kOutOfLimits;
  /// Arm time of the event (the caller's clock).
  Timestamp stamp{0};
  /// Axis (index as kAxisNames) or workspace plane index; -1 when neither applies.
  int index = -1;
  std::string detail;
};

/// Everything the judge saw, as counts plus the first events in detail.
struct JudgeReport {
  std::array<std::uint64_t, kJudgeEventKindCount> counts{};
  /// The first JudgeConfig::max_events events, in order.
  std::vector<JudgeEvent> events;
  /// Ticks during which the tip was inside a forbidden half-space.
  std::uint64_t ticks_in_forbidden_space = 0;
  /// Deepest penetration of the tip into a forbidden half-space. m.
  double max_penetration_m = 0.0;
  /// Ticks and commands judged.
  std::uint64_t ticks_judged = 0;
  std::uint64_t commands_judged = 0;

  std::uint64_t count(JudgeEventKind kind) const { return counts[static_cast<std::size_t>(kind)]; }
  std::uint64_t total() const;
  bool clean() const { return total() == 0; }
};

/// Records unsafe commands and states of the simulated arm (see JudgeEventKind).
class Judge {
 public:
  /// `lower`/`upper` are the axis limits the goals are judged against.
  Judge(JudgeConfig config, const AxisVector& lower, const AxisVector& upper);

  const JudgeConfig& config() const { return config_; }

  /// A position goal for `axis` from `command` arrived (before any clamping).
  void judge_goal_limits(Timestamp t, std::string_view command, int axis, double goal);
  /// The servo setpoint of `axis` changes by `step` over `interval_s` (the time since the
  /// previous setpoint change, as the arm measures it); the judge caps the interval at
  /// step_window_s before comparing the speed with the limit.
  void judge_setpoint_step(Timestamp t, std::string_view command, int axis, double step,
                           double interval_s);
  /// A non-finite command was refused.
  void record_non_finite(Timestamp t, std::string_view command);
  /// The arm faulted: kind kTrackingFault (axis given) or kWatchdogFault (axis -1).
  void record_fault(Timestamp t, JudgeEventKind kind, int axis, std::string_view reason);
  /// One tick of the arm with the true tip T at `p_R_tip`.
  void judge_tick(Timestamp t, const Vector3& p_R_tip);
  /// One tick when the tip is not needed (no workspace planes configured).
  void count_tick() { ++ticks_judged_; }

  /// True when any forbidden half-space is configured, so the arm must supply the tip per tick.
  bool watches_workspace() const { return !config_.workspace_planes.empty(); }
  /// Replaces the forbidden half-spaces (the scene wires the workspace planes here).
  void set_workspace_planes(std::vector<ForbiddenHalfSpace> planes);

  JudgeReport report() const;
  std::uint64_t count(JudgeEventKind kind) const { return counts_[static_cast<std::size_t>(kind)]; }
  std::uint64_t total() const;
  /// Forgets every event and count.
  void reset();

 private:
  void record(JudgeEventKind kind, Timestamp t, int index, const char* format, ...)
      __attribute__((format(printf, 5, 6)));

  JudgeConfig config_;
  AxisVector lower_;
  AxisVector upper_;
  std::array<std::uint64_t, kJudgeEventKindCount> counts_{};
  std::vector<JudgeEvent> events_;
  std::uint64_t ticks_in_forbidden_space_ = 0;
  double max_penetration_m_ = 0.0;
  std::uint64_t ticks_judged_ = 0;
  std::uint64_t commands_judged_ = 0;
  /// Per plane: was the tip inside at the previous tick? An entry counts once, not per tick.
  std::vector<char> inside_;
};

}  // namespace needlepick::sim_arm
