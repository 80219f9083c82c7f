// Summary statistics of samples, shared by the benchmarks and the evaluation.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace needlepick {

/// The q-quantile by linear interpolation between closest ranks (numpy's default), on a sorted
/// copy. NaN without samples.
inline double percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

/// Arithmetic mean; NaN without samples.
inline double mean_of(const std::vector<double>& v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  double s = 0.0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

}  // namespace needlepick
