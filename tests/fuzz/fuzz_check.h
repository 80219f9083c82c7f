// Invariant checks for the fuzz targets: a violated promise aborts, which libFuzzer reports as a
// crash and saves the input — the same as a sanitizer finding.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <nlohmann/json.hpp>

#define NEEDLEPICK_FUZZ_CHECK(condition)                                               \
  do {                                                                                 \
    if (!(condition)) {                                                                \
      std::fprintf(stderr, "%s:%d: fuzz invariant violated: %s\n", __FILE__, __LINE__, \
                   #condition);                                                        \
      std::abort();                                                                    \
    }                                                                                  \
  } while (false)

namespace needlepick::fuzz {

/// Whether `j` turns into text: dump() throws on invalid UTF-8, as the server's send_json and
/// HTTP reply would, so a response it refuses would escape the server's handler.
inline bool serialises(const nlohmann::json& j) {
  try {
    (void)j.dump();
    return true;
  } catch (const nlohmann::json::exception&) {
    return false;
  }
}

}  // namespace needlepick::fuzz
