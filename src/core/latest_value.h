// Latest-value mailbox (a triple buffer) for hand-offs where only the newest state matters:
// needle estimates, joint targets, telemetry snapshots. One writer and one reader, both
// wait-free and allocation-free after construction; the reader always gets a complete value,
// never a torn one, and can tell whether it is new since its last read.
//
// Hand-written because no Debian-packaged library offers a triple buffer; a seqlock would need
// racy non-atomic copies that are undefined behaviour in C++ and flagged by TSan.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>

namespace needlepick {

template <typename T>
class LatestValue {
 public:
  LatestValue() = default;
  explicit LatestValue(const T& initial) { buffers_.fill(initial); }
  LatestValue(const LatestValue&) = delete;
  LatestValue& operator=(const LatestValue&) = delete;

  /// Writer side: publishes a new value, replacing any the reader has not taken yet.
  void write(const T& value) {
    buffers_[back_] = value;
    const std::uint32_t previous = middle_.exchange(back_ | kFreshBit, std::memory_order_acq_rel);
    back_ = previous & kIndexMask;
    writes_.fetch_add(1, std::memory_order_relaxed);
  }

  /// Reader side: returns true and updates `out` when a value newer than the last read exists.
  bool read_if_new(T& out) {
    if ((middle_.load(std::memory_order_acquire) & kFreshBit) == 0) return false;
    const std::uint32_t previous = middle_.exchange(front_, std::memory_order_acq_rel);
    front_ = previous & kIndexMask;
    out = buffers_[front_];
    return true;
  }

  /// Reader side: the newest value (the last one read if nothing new arrived).
  const T& read() {
    if ((middle_.load(std::memory_order_acquire) & kFreshBit) != 0) {
      const std::uint32_t previous = middle_.exchange(front_, std::memory_order_acq_rel);
      front_ = previous & kIndexMask;
    }
    return buffers_[front_];
  }

  /// Number of writes since construction (any thread, approximate).
  std::uint64_t writes() const { return writes_.load(std::memory_order_relaxed); }

 private:
  static constexpr std::uint32_t kFreshBit = 0x4;
  static constexpr std::uint32_t kIndexMask = 0x3;

  std::array<T, 3> buffers_{};
  std::uint32_t back_ = 0;                // writer-owned
  std::atomic<std::uint32_t> middle_{1};  // shared: index | fresh bit
  std::uint32_t front_ = 2;               // reader-owned
  std::atomic<std::uint64_t> writes_{0};
};

}  // namespace needlepick
