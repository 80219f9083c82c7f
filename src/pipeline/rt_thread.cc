#include "pipeline/rt_thread.h"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <cerrno>
#include <cstring>
#include <ctime>

namespace needlepick::pipeline {

Timestamp monotonic_now() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return Timestamp(static_cast<std::int64_t>(ts.tv_sec) * 1000000000LL + ts.tv_nsec);
}

void sleep_until(Timestamp deadline) {
  timespec ts{};
  const std::int64_t ns = deadline.count();
  ts.tv_sec = static_cast<time_t>(ns / 1000000000LL);
  ts.tv_nsec = static_cast<long>(ns % 1000000000LL);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

std::string apply_realtime(const RealtimeOptions& o) {
  std::string warning;
  if (o.fifo_priority > 0) {
    sched_param p{};
    p.sched_priority = o.fifo_priority;
    const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p);
    if (rc != 0) {
      warning += "SCHED_FIFO " + std::to_string(o.fifo_priority) + " refused (" +
                 std::strerror(rc) + "); running with the default scheduler. ";
    }
  }
  if (o.cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(static_cast<unsigned>(o.cpu), &set);
    const int rc = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
    if (rc != 0) {
      warning +=
          "affinity to CPU " + std::to_string(o.cpu) + " refused (" + std::strerror(rc) + "). ";
    }
  }
  return warning;
}

std::string lock_memory() {
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
    return std::string("mlockall refused (") + std::strerror(errno) + "); memory may page.";
  }
  return "";
}

}  // namespace needlepick::pipeline
