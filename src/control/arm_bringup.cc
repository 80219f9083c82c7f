#include "control/arm_bringup.h"

namespace needlepick::control {

void ArmBringup::start(Timestamp now) {
  phase_ = Phase::kWaiting;
  answered_ = false;
  found_fault_ = false;
  sent_at_ = now;
}

void ArmBringup::start_after_enable(Timestamp now) {
  phase_ = Phase::kEnabling;
  answered_ = false;
  found_fault_ = false;
  sent_at_ = now;
}

std::optional<StateCommand> ArmBringup::step(Timestamp now, const RobotState& state) {
  if (!active() || state.stale) return std::nullopt;
  const OperatingStateReport& op = state.operating_state;
  const bool enabled = op.state == OperatingState::kEnabled;
  const bool retry_due = now - sent_at_ >= retry_interval_;
  if (phase_ == Phase::kWaiting) {  // the first look at the arm
    if (!state.operating_state_received) return std::nullopt;
    if (op.state == OperatingState::kFault || op.state == OperatingState::kPaused) {
      found_fault_ = true;
      phase_ = Phase::kFailed;
      return std::nullopt;
    }
    if (enabled) {
      phase_ = Phase::kEnabling;  // enabled: home it if needed (below, this same step)
      answered_ = true;
    } else {
      phase_ = Phase::kEnabling;
      sent_at_ = now;
      if (op.is_busy) {  // already powering
        answered_ = true;
        return std::nullopt;
      }
      return StateCommand::kEnable;
    }
  }
  if (phase_ == Phase::kEnabling) {
    if (enabled && !op.is_busy) {
      if (op.is_homed) {
        phase_ = Phase::kDone;
        return std::nullopt;
      }
      phase_ = Phase::kHoming;
      answered_ = false;
      sent_at_ = now;
      return StateCommand::kHome;
    }
    // POWERING (DISABLED and busy) or ENABLED and busy: the enable has landed.
    if (enabled || (op.state == OperatingState::kDisabled && op.is_busy)) {
      answered_ = true;
      return std::nullopt;
    }
    // DISABLED, FAULT or PAUSED. After an answer that is a new fault (or an operator elsewhere):
    // never re-enabled by us. Before one, the enable may have been lost: repeat it.
    if (answered_ || op.state == OperatingState::kPaused) {
      phase_ = Phase::kFailed;
      return std::nullopt;
    }
    if (!retry_due) return std::nullopt;
    sent_at_ = now;
    ++retries_;
    return StateCommand::kEnable;
  }
  // Homing.
  if (!enabled) {  // faulted, disabled or paused while homing
    phase_ = Phase::kFailed;
    return std::nullopt;
  }
  if (op.is_busy) {
    answered_ = true;
    return std::nullopt;
  }
  if (op.is_homed) {
    phase_ = Phase::kDone;
    return std::nullopt;
  }
  if (answered_) {  // homing started and was stopped (a hold): not ours to restart
    phase_ = Phase::kFailed;
    return std::nullopt;
  }
  if (!retry_due) return std::nullopt;
  sent_at_ = now;
  ++retries_;
  return StateCommand::kHome;
}

}  // namespace needlepick::control
