#include "core/time.h"

#include <catch2/catch.hpp>

using namespace needlepick;
using namespace std::chrono_literals;

TEST_CASE("Simulated clock moves only when advanced", "[core][time]") {
  SimulatedClock clock;
  CHECK(clock.now() == 0ns);
  clock.advance(1ms);
  clock.advance(500us);
  CHECK(clock.now() == 1500us);
  clock.set(Timestamp{10s});
  CHECK(to_seconds(clock.now()) == 10.0);
}

TEST_CASE("Steady clock is monotonic", "[core][time]") {
  SteadyClock clock;
  const Timestamp a = clock.now();
  const Timestamp b = clock.now();
  CHECK(b >= a);
}

TEST_CASE("Stamped age", "[core][time]") {
  Stamped<int> s{42, Timestamp{5ms}, 7};
  CHECK(age(s, Timestamp{8ms}) == 3ms);
  CHECK(age(s, Timestamp{1ms}) == 0ms);  // clock skew is never a negative age
  CHECK(from_seconds(0.25) == 250ms);
}
