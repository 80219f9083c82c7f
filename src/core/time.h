// Time for the pipeline and the simulator. Every hand-off is stamped with a `Timestamp` from a
// `Clock`: the steady clock in real-time runs, a `SimulatedClock` advanced explicitly by the
// lock-step runner, so the same stages run faster than real time and deterministically.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>

namespace needlepick {

/// Nanoseconds since the owning clock's epoch (process start for the steady clock, 0 for a
/// simulated clock). Timestamps from different clocks are not comparable.
using Timestamp = std::chrono::nanoseconds;
using Duration = std::chrono::nanoseconds;

inline constexpr double to_seconds(Duration d) { return std::chrono::duration<double>(d).count(); }
inline constexpr Duration from_seconds(double s) {
  return std::chrono::duration_cast<Duration>(std::chrono::duration<double>(s));
}
/// |a − b| (e.g. the skew between a stereo pair's two eye stamps).
inline constexpr Duration abs_difference(Timestamp a, Timestamp b) { return a > b ? a - b : b - a; }

/// Source of the current time. Implementations are thread-safe and never block.
class Clock {
 public:
  virtual ~Clock() = default;
  virtual Timestamp now() const noexcept = 0;
};

/// Monotonic wall-clock time, measured from the construction of the clock.
class SteadyClock final : public Clock {
 public:
  SteadyClock() : epoch_(std::chrono::steady_clock::now()) {}
  Timestamp now() const noexcept override {
    return std::chrono::duration_cast<Duration>(std::chrono::steady_clock::now() - epoch_);
  }

 private:
  std::chrono::steady_clock::time_point epoch_;
};

/// Time that moves only when told to. One thread advances it; any thread may read it.
class SimulatedClock final : public Clock {
 public:
  explicit SimulatedClock(Timestamp start = Timestamp{0}) : now_ns_(start.count()) {}
  Timestamp now() const noexcept override {
    return Timestamp{now_ns_.load(std::memory_order_acquire)};
  }
  void advance(Duration dt) noexcept { now_ns_.fetch_add(dt.count(), std::memory_order_acq_rel); }
  void set(Timestamp t) noexcept { now_ns_.store(t.count(), std::memory_order_release); }

 private:
  std::atomic<std::int64_t> now_ns_;
};

/// A value with the time it describes and a sequence number that increases by one per new value
/// from its producer, so consumers can tell fresh data from stale or skipped data.
template <typename T>
struct Stamped {
  T value{};
  Timestamp stamp{0};
  std::uint64_t seq = 0;
};

/// Age of a stamped value at `now`; negative ages (clock skew) count as zero.
template <typename T>
Duration age(const Stamped<T>& s, Timestamp now) {
  return now > s.stamp ? now - s.stamp : Duration{0};
}

}  // namespace needlepick
