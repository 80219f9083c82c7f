// Summary statistics of samples, shared by the benchmarks and the evaluation.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <optional>
#include <vector>

namespace needlepick {

/// The q-quantile by linear interpolation between closest ranks (numpy's default) of samples
/// already sorted ascending. NaN without samples.
inline double percentile_of_sorted(const std::vector<double>& v, double q) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

/// The q-quantile as percentile_of_sorted, on a sorted copy. NaN without samples.
inline double percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return percentile_of_sorted(v, q);
}

/// Arithmetic mean; NaN without samples.
inline double mean_of(const std::vector<double>& v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  double s = 0.0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

/// The five numbers of a box plot (smallest, quartiles by percentile_of_sorted, largest), the
/// mean and the sample count.
struct BoxSummary {
  double min = 0.0;
  double p25 = 0.0;
  double median = 0.0;
  double p75 = 0.0;
  double max = 0.0;
  double mean = 0.0;
  std::size_t count = 0;
};

/// The box summary of `v`; nullopt without samples.
inline std::optional<BoxSummary> box_summary(std::vector<double> v) {
  if (v.empty()) return std::nullopt;
  std::sort(v.begin(), v.end());
  return BoxSummary{v.front(),
                    percentile_of_sorted(v, 0.25),
                    percentile_of_sorted(v, 0.5),
                    percentile_of_sorted(v, 0.75),
                    v.back(),
                    mean_of(v),
                    v.size()};
}

}  // namespace needlepick
