// Invariant checks for the fuzz targets: a violated promise aborts, which libFuzzer reports as a
// crash and saves the input — the same as a sanitizer finding.
#pragma once

#include <cstdio>
#include <cstdlib>

#define NEEDLEPICK_FUZZ_CHECK(condition)                                               \
  do {                                                                                 \
    if (!(condition)) {                                                                \
      std::fprintf(stderr, "%s:%d: fuzz invariant violated: %s\n", __FILE__, __LINE__, \
                   #condition);                                                        \
      std::abort();                                                                    \
    }                                                                                  \
  } while (false)
