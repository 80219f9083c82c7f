// Real-time helpers for pipeline threads: absolute-deadline sleeps on CLOCK_MONOTONIC and
// optional SCHED_FIFO / CPU affinity / mlockall that fall back with a warning when the process is
// not permitted (CI, containers). Linux only.
#pragma once

#include <string>

#include "core/time.h"

namespace needlepick::pipeline {

/// CLOCK_MONOTONIC now (the same clock as SteadyClock's steady_clock on Linux/glibc).
Timestamp monotonic_now();
/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline` (restarts on EINTR).
void sleep_until(Timestamp deadline);

struct RealtimeOptions {
  /// Ask for SCHED_FIFO at this priority (1..99); 0 keeps the default scheduler.
  int fifo_priority = 0;
  /// Pin the thread to this CPU; -1 leaves it free.
  int cpu = -1;
};

/// Applies `options` to the calling thread; returns "" or a warning saying what was refused.
std::string apply_realtime(const RealtimeOptions& options);
/// mlockall(MCL_CURRENT | MCL_FUTURE); returns "" or a warning.
std::string lock_memory();

}  // namespace needlepick::pipeline
