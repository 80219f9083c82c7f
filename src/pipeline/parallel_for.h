// Runs independent jobs on worker threads (used by the evaluation to run trials in parallel).
// Header-only; pipeline/ is the only module that owns threads.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace needlepick::pipeline {

/// Calls `make_worker(w)` once on each of `workers` threads (w = 0 .. workers−1) to build that
/// thread's state, then `run(state, i)` for every i in [0, count) exactly once, distributing
/// indices dynamically. Returns after all finished; rethrows the first exception.
template <typename MakeWorker, typename Run>
void parallel_for(std::size_t workers, std::size_t count, MakeWorker make_worker, Run run) {
  workers = std::clamp<std::size_t>(workers, 1, std::max<std::size_t>(count, 1));
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto body = [&](std::size_t w) {
    try {
      auto state = make_worker(w);
      for (std::size_t i = next++; i < count; i = next++) run(*state, i);
    } catch (...) {
      const std::lock_guard<std::mutex> lock(error_mutex);
      if (!error) error = std::current_exception();
      next = count;
    }
  };
  if (workers == 1) {
    body(0);
  } else {
    std::vector<std::thread> threads;
    threads.reserve(workers);
    for (std::size_t w = 0; w < workers; ++w) threads.emplace_back(body, w);
    for (std::thread& t : threads) t.join();
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace needlepick::pipeline
