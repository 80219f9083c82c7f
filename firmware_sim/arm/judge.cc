#include "firmware_sim/arm/judge.h"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <numeric>

namespace needlepick::sim_arm {

std::string_view judge_event_kind_name(JudgeEventKind kind) {
  switch (kind) {
    case JudgeEventKind::kOutOfLimits:
      return "out_of_limits";
    case JudgeEventKind::kVelocityLimit:
      return "velocity_limit";
    case JudgeEventKind::kNonFinite:
      return "non_finite";
    case JudgeEventKind::kTrackingFault:
      return "tracking_fault";
    case JudgeEventKind::kWatchdogFault:
      return "watchdog_fault";
    case JudgeEventKind::kWorkspace:
      return "workspace";
  }
  return "unknown";
}

std::uint64_t JudgeReport::total() const {
  return std::accumulate(counts.begin(), counts.end(), std::uint64_t{0});
}

Judge::Judge(JudgeConfig config, const AxisVector& lower, const AxisVector& upper)
    : config_(std::move(config)), lower_(lower), upper_(upper) {
  events_.reserve(static_cast<std::size_t>(config_.max_events));
  inside_.assign(config_.workspace_planes.size(), 0);
}

void Judge::set_workspace_planes(std::vector<ForbiddenHalfSpace> planes) {
  config_.workspace_planes = std::move(planes);
  inside_.assign(config_.workspace_planes.size(), 0);
}

void Judge::record(JudgeEventKind kind, Timestamp t, int index, const char* format, ...) {
  ++counts_[static_cast<std::size_t>(kind)];
  // Details are formatted only while there is room for them, so a controller that misbehaves
  // every tick costs a counter increment per tick, not a string.
  if (events_.size() >= static_cast<std::size_t>(config_.max_events)) return;
  char buffer[256];
  va_list args;
  va_start(args, format);
  std::vsnprintf(buffer, sizeof buffer, format, args);
  va_end(args);
  events_.push_back(JudgeEvent{kind, t, index, std::string(buffer)});
}

void Judge::judge_goal_limits(Timestamp t, std::string_view command, int axis, double goal) {
  ++commands_judged_;
  const double lo = lower_[axis];
  const double hi = upper_[axis];
  if (goal < lo || goal > hi) {
    record(JudgeEventKind::kOutOfLimits, t, axis, "%.*s %.*s goal %.6g outside [%.6g, %.6g]",
           static_cast<int>(command.size()), command.data(),
           static_cast<int>(kAxisNames[static_cast<std::size_t>(axis)].size()),
           kAxisNames[static_cast<std::size_t>(axis)].data(), goal, lo, hi);
  }
}

void Judge::judge_setpoint_step(Timestamp t, std::string_view command, int axis, double step,
                                double interval_s) {
  const double interval = std::min(interval_s, config_.step_window_s);
  if (!(interval > 0.0)) return;
  const double speed = std::abs(step) / interval;
  const double limit = config_.velocity_limits[static_cast<std::size_t>(axis)];
  if (speed > limit * (1.0 + config_.velocity_tolerance)) {
    record(JudgeEventKind::kVelocityLimit, t, axis,
           "%.*s %.*s step %.6g over %.3g ms = %.6g/s, limit %.6g/s",
           static_cast<int>(command.size()), command.data(),
           static_cast<int>(kAxisNames[static_cast<std::size_t>(axis)].size()),
           kAxisNames[static_cast<std::size_t>(axis)].data(), step, interval * 1e3, speed, limit);
  }
}

void Judge::record_non_finite(Timestamp t, std::string_view command) {
  ++commands_judged_;
  record(JudgeEventKind::kNonFinite, t, -1, "%.*s with a non-finite value refused",
         static_cast<int>(command.size()), command.data());
}

void Judge::record_fault(Timestamp t, JudgeEventKind kind, int axis, std::string_view reason) {
  record(kind, t, axis, "%.*s", static_cast<int>(reason.size()), reason.data());
}

void Judge::judge_tick(Timestamp t, const Vector3& p_R_tip) {
  ++ticks_judged_;
  bool inside_any = false;
  for (std::size_t i = 0; i < config_.workspace_planes.size(); ++i) {
    const ForbiddenHalfSpace& plane = config_.workspace_planes[i];
    const double depth = -plane.n_R_outward.dot(p_R_tip - plane.p_R_point);
    const bool inside = plane.contains(p_R_tip);
    if (inside) {
      inside_any = true;
      max_penetration_m_ = std::max(max_penetration_m_, depth);
      if (!inside_[i]) {
        record(JudgeEventKind::kWorkspace, t, static_cast<int>(i),
               "tip entered forbidden half-space %zu at (%.4f, %.4f, %.4f) m", i, p_R_tip.x(),
               p_R_tip.y(), p_R_tip.z());
      }
    }
    inside_[i] = inside ? 1 : 0;
  }
  if (inside_any) ++ticks_in_forbidden_space_;
}

JudgeReport Judge::report() const {
  JudgeReport r;
  r.counts = counts_;
  r.events = events_;
  r.ticks_in_forbidden_space = ticks_in_forbidden_space_;
  r.max_penetration_m = max_penetration_m_;
  r.ticks_judged = ticks_judged_;
  r.commands_judged = commands_judged_;
  return r;
}

std::uint64_t Judge::total() const {
  return std::accumulate(counts_.begin(), counts_.end(), std::uint64_t{0});
}

void Judge::reset() {
  counts_.fill(0);
  events_.clear();
  ticks_in_forbidden_space_ = 0;
  max_penetration_m_ = 0.0;
  ticks_judged_ = 0;
  commands_judged_ = 0;
  std::fill(inside_.begin(), inside_.end(), 0);
}

}  // namespace needlepick::sim_arm
