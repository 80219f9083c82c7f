// Optional file options of the benchmarks: an empty path stands for the shipped default.
#pragma once

#include <filesystem>

namespace needlepick::bench {

/// `p`, or `fallback` when `p` is empty.
inline std::filesystem::path or_default(const std::filesystem::path& p,
                                        const std::filesystem::path& fallback) {
  return p.empty() ? fallback : p;
}

}  // namespace needlepick::bench
