// Bring-up of the arm to ENABLED and homed (`enable`, then `home`), as a step object: given the
// robot state and the time, it says which state command to send, if any.
//
// Why a step object and not two one-shot commands: with the `dvrk` backend the commands travel
// as UDP datagrams with no acks (sawSocketStreamer), so an `enable` or a `home` can be lost; a
// bring-up that sends each once then waits for ever (and `run` gives up after its timeout). So a
// request is repeated every `retry_interval` until the arm shows that it got it (POWERING,
// ENABLED, HOMING or homed) — both commands are idempotent on the dVRK (an `enable` while
// powering and a `home` while homing are ignored).
//
// What it never does: recover from a fault by itself. start() sends nothing until it has seen
// the arm: one found in FAULT (or PAUSED) is left as it is (`found_fault()`: a restarted
// controller must report a tripped watchdog, not clear it and home the arm); one found ENABLED
// and homed is left alone. An `enable` is repeated only while the arm has not answered at all;
// once it has, a FAULT or DISABLED ends the bring-up (`failed()`), and so does any other state
// command from the operator (cancel()).
#pragma once

#include <optional>

#include "core/time.h"
#include "robot_io/robot_io.h"

namespace needlepick::control {

class ArmBringup {
 public:
  /// Repeat of an unanswered `enable` or `home`. Default 0.2 s: several state periods of the
  /// dVRK stream (10 ms), far shorter than a bring-up.
  explicit ArmBringup(Duration retry_interval = std::chrono::milliseconds(200))
      : retry_interval_(retry_interval) {}

  /// Starts a bring-up at `now`: the first fresh state decides whether to enable, home, or
  /// leave the arm alone.
  void start(Timestamp now);
  /// Starts a bring-up after the caller (the operator) has sent `enable` at `now`.
  void start_after_enable(Timestamp now);
  /// Ends it without success (the operator sent another state command).
  void cancel() { phase_ = Phase::kIdle; }

  /// The state command to send now, if any. Does nothing while the state is stale.
  std::optional<StateCommand> step(Timestamp now, const RobotState& state);

  bool active() const {
    return phase_ == Phase::kWaiting || phase_ == Phase::kEnabling || phase_ == Phase::kHoming;
  }
  bool done() const { return phase_ == Phase::kDone; }
  /// The bring-up stopped without success: the arm was found in FAULT or PAUSED, or it
  /// answered and then faulted or was disabled.
  bool failed() const { return phase_ == Phase::kFailed; }
  /// The arm was in FAULT (or PAUSED) when start() first saw it: left so, for the operator.
  bool found_fault() const { return found_fault_; }
  /// Commands repeated because the arm had not answered (figures for the reliability notes).
  int retries() const { return retries_; }

 private:
  enum class Phase { kIdle, kWaiting, kEnabling, kHoming, kDone, kFailed };

  Duration retry_interval_;
  Phase phase_ = Phase::kIdle;
  bool answered_ = false;  // the current request was seen taking effect
  Timestamp sent_at_{0};
  int retries_ = 0;
  bool found_fault_ = false;
};

}  // namespace needlepick::control
