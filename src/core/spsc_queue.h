// Bounded single-producer/single-consumer queue over storage allocated once at construction,
// for hand-offs where every item matters (frames, commands). Wait-free on both sides: a full
// queue refuses the push (the producer decides what to drop), an empty queue returns nothing.
//
// Hand-written rather than taken from Boost.Lockfree because boost::lockfree::spsc_queue needs a
// default-constructible T and gives no drop accounting; this one is ~60 lines and tested under
// TSan (tests/unit/core/spsc_queue_test.cc).
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <new>
#include <optional>
#include <stdexcept>
#include <vector>

namespace needlepick {

// 64 bytes is the cache line on every x86-64 and most ARM cores we target;
// std::hardware_destructive_interference_size triggers an ABI warning in g++ 12.
inline constexpr std::size_t kCacheLineBytes = 64;

template <typename T>
class SpscQueue {
 public:
  /// `capacity` items can be queued at once; it must be at least 1.
  explicit SpscQueue(std::size_t capacity) : slots_(capacity + 1) {
    if (capacity == 0) throw std::invalid_argument("SpscQueue capacity must be at least 1");
  }
  SpscQueue(const SpscQueue&) = delete;
  SpscQueue& operator=(const SpscQueue&) = delete;

  /// Producer side. Returns false, and counts a drop, when the queue is full.
  bool try_push(T item) {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    const std::size_t next = increment(tail);
    if (next == head_cache_) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (next == head_cache_) {
        rejected_.fetch_add(1, std::memory_order_relaxed);
        return false;
      }
    }
    slots_[tail] = std::move(item);
    tail_.store(next, std::memory_order_release);
    return true;
  }

  /// Consumer side.
  std::optional<T> try_pop() {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head == tail_cache_) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (head == tail_cache_) return std::nullopt;
    }
    std::optional<T> out(std::move(slots_[head]));
    head_.store(increment(head), std::memory_order_release);
    return out;
  }

  std::size_t capacity() const { return slots_.size() - 1; }
  /// Approximate from any thread; exact from either end when the other is idle.
  std::size_t size() const {
    const std::size_t head = head_.load(std::memory_order_acquire);
    const std::size_t tail = tail_.load(std::memory_order_acquire);
    return tail >= head ? tail - head : slots_.size() - head + tail;
  }
  /// Pushes refused because the queue was full, since construction.
  std::uint64_t rejected() const { return rejected_.load(std::memory_order_relaxed); }

 private:
  std::size_t increment(std::size_t i) const { return i + 1 == slots_.size() ? 0 : i + 1; }

  std::vector<T> slots_;
  alignas(kCacheLineBytes) std::atomic<std::size_t> head_{0};
  std::size_t tail_cache_ = 0;  // consumer's copy of tail_
  alignas(kCacheLineBytes) std::atomic<std::size_t> tail_{0};
  std::size_t head_cache_ = 0;  // producer's copy of head_
  alignas(kCacheLineBytes) std::atomic<std::uint64_t> rejected_{0};
};

}  // namespace needlepick
