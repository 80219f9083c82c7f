#include "core/spsc_queue.h"

#include <catch2/catch.hpp>
#include <memory>
#include <thread>

using namespace needlepick;

TEST_CASE("SPSC queue is FIFO and bounded", "[core][handoff]") {
  SpscQueue<int> q(3);
  CHECK(q.capacity() == 3);
  CHECK_FALSE(q.try_pop().has_value());
  CHECK(q.try_push(1));
  CHECK(q.try_push(2));
  CHECK(q.try_push(3));
  CHECK_FALSE(q.try_push(4));
  CHECK(q.rejected() == 1);
  CHECK(q.size() == 3);
  CHECK(*q.try_pop() == 1);
  CHECK(q.try_push(5));
  CHECK(*q.try_pop() == 2);
  CHECK(*q.try_pop() == 3);
  CHECK(*q.try_pop() == 5);
  CHECK_FALSE(q.try_pop().has_value());
  CHECK_THROWS_AS(SpscQueue<int>(0), std::invalid_argument);
}

TEST_CASE("SPSC queue moves move-only items", "[core][handoff]") {
  SpscQueue<std::unique_ptr<int>> q(2);
  CHECK(q.try_push(std::make_unique<int>(9)));
  auto item = q.try_pop();
  REQUIRE(item.has_value());
  CHECK(**item == 9);
}

TEST_CASE("SPSC queue stress: two threads, every item once and in order",
          "[core][handoff][threaded]") {
  constexpr std::uint64_t kItems = 200000;
  SpscQueue<std::uint64_t> q(64);
  std::thread producer([&] {
    for (std::uint64_t i = 0; i < kItems;) {
      if (q.try_push(i)) {
        ++i;
      } else {
        std::this_thread::yield();
      }
    }
  });
  std::uint64_t expected = 0;
  bool in_order = true;
  while (expected < kItems) {
    if (auto v = q.try_pop()) {
      in_order = in_order && (*v == expected);
      ++expected;
    } else {
      std::this_thread::yield();
    }
  }
  producer.join();
  CHECK(in_order);
  CHECK_FALSE(q.try_pop().has_value());
}
