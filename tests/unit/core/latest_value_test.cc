#include "core/latest_value.h"

#include <catch2/catch.hpp>
#include <thread>

#include "core/time.h"

using namespace needlepick;

TEST_CASE("Latest value: newest wins, read_if_new reports freshness", "[core][handoff]") {
  LatestValue<int> box(-1);
  int out = 0;
  CHECK_FALSE(box.read_if_new(out));
  CHECK(box.read() == -1);
  box.write(1);
  box.write(2);
  CHECK(box.read_if_new(out));
  CHECK(out == 2);
  CHECK_FALSE(box.read_if_new(out));
  CHECK(box.read() == 2);
  box.write(3);
  CHECK(box.read() == 3);
  CHECK(box.writes() == 3);
}

namespace {
// A value whose consistency can be checked: every field derives from seq.
struct Sample {
  std::uint64_t seq = 0;
  std::array<std::uint64_t, 16> payload{};
  bool consistent() const {
    for (std::size_t i = 0; i < payload.size(); ++i) {
      if (payload[i] != seq * 31 + i) return false;
    }
    return true;
  }
};
}  // namespace

TEST_CASE("Latest value stress: never torn, never older than a previous read",
          "[core][handoff][threaded]") {
  constexpr std::uint64_t kWrites = 200000;
  LatestValue<Stamped<Sample>> box;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (std::uint64_t s = 1; s <= kWrites; ++s) {
      Stamped<Sample> v;
      v.seq = s;
      v.value.seq = s;
      for (std::size_t i = 0; i < v.value.payload.size(); ++i) v.value.payload[i] = s * 31 + i;
      box.write(v);
    }
    done.store(true);
  });
  std::uint64_t last = 0;
  bool torn = false;
  bool backwards = false;
  std::uint64_t reads = 0;
  Stamped<Sample> v;
  while (!done.load() || last < kWrites) {
    if (box.read_if_new(v)) {
      ++reads;
      torn = torn || !v.value.consistent() || v.value.seq != v.seq;
      backwards = backwards || v.seq <= last;
      last = v.seq;
    }
  }
  writer.join();
  CHECK_FALSE(torn);
  CHECK_FALSE(backwards);
  CHECK(last == kWrites);
  CHECK(reads > 0);
}
