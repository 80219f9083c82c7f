// Per-thread timing statistics: period mean/std/max, compute time, overruns — updated
// by the thread itself without allocating, published as a plain struct.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

#include "core/time.h"

namespace needlepick::pipeline {

struct TimingStats {
  std::uint64_t iterations = 0;
  std::uint64_t overruns = 0;  // compute longer than the period, or a deadline missed by > 1 period
  double nominal_period_s = 0.0;
  double period_mean_s = 0.0;
  double period_std_s = 0.0;
  double period_max_s = 0.0;
  double compute_mean_s = 0.0;
  double compute_max_s = 0.0;
  /// Largest lateness of a wake-up after its deadline (absolute-deadline loops). Unit: s.
  double wakeup_late_max_s = 0.0;
};

/// Welford running statistics of the loop period and the compute time.
class ThreadTiming {
 public:
  explicit ThreadTiming(double nominal_period_s) { stats_.nominal_period_s = nominal_period_s; }

  /// Call at the start of each iteration with the time it woke (and, for deadline loops, how
  /// late it woke), and at its end with the time it finished.
  void begin(Timestamp woke, double late_s = 0.0) {
    if (have_last_) {
      const double p = to_seconds(woke - last_begin_);
      ++n_period_;
      const double d = p - stats_.period_mean_s;
      stats_.period_mean_s += d / static_cast<double>(n_period_);
      m2_ += d * (p - stats_.period_mean_s);
      stats_.period_std_s =
          n_period_ > 1 ? std::sqrt(m2_ / static_cast<double>(n_period_ - 1)) : 0.0;
      stats_.period_max_s = std::max(stats_.period_max_s, p);
      if (stats_.nominal_period_s > 0.0 && p > 2.0 * stats_.nominal_period_s) ++stats_.overruns;
    }
    stats_.wakeup_late_max_s = std::max(stats_.wakeup_late_max_s, late_s);
    last_begin_ = woke;
    have_last_ = true;
  }
  void end(Timestamp done) {
    const double c = to_seconds(done - last_begin_);
    ++stats_.iterations;
    stats_.compute_mean_s += (c - stats_.compute_mean_s) / static_cast<double>(stats_.iterations);
    stats_.compute_max_s = std::max(stats_.compute_max_s, c);
    if (stats_.nominal_period_s > 0.0 && c > stats_.nominal_period_s) ++stats_.overruns;
  }
  const TimingStats& stats() const { return stats_; }

 private:
  TimingStats stats_;
  Timestamp last_begin_{0};
  bool have_last_ = false;
  std::uint64_t n_period_ = 0;
  double m2_ = 0.0;
};

/// Fixed-bin latency histogram (0.1 ms bins up to 100 ms), allocation-free, for the glass-to-
/// servo latency measured in the 1 kHz thread.
class LatencyHistogram {
 public:
  static constexpr int kBins = 1000;
  static constexpr double kBin_s = 1e-4;
  void add(double seconds) {
    const int bin = std::clamp(static_cast<int>(seconds / kBin_s), 0, kBins - 1);
    ++bins_[static_cast<std::size_t>(bin)];
    ++count_;
  }
  std::uint64_t count() const { return count_; }
  /// The q-quantile (upper edge of its bin). Unit: s. NaN without samples.
  double quantile(double q) const {
    if (count_ == 0) return std::nan("");
    const auto target = static_cast<std::uint64_t>(std::ceil(q * static_cast<double>(count_)));
    std::uint64_t seen = 0;
    for (int i = 0; i < kBins; ++i) {
      seen += bins_[static_cast<std::size_t>(i)];
      if (seen >= std::max<std::uint64_t>(target, 1)) return (i + 1) * kBin_s;
    }
    return kBins * kBin_s;
  }

 private:
  std::array<std::uint64_t, kBins> bins_{};
  std::uint64_t count_ = 0;
};

}  // namespace needlepick::pipeline
