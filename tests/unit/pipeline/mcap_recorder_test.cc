// The recorder's hand-off to its writer thread: everything queued is in the file after close,
// by channel and in order; a full queue or a stopped recording drops and counts; a write that
// fails (a full disk, simulated with RLIMIT_FSIZE) stops the recording with the reason, and the
// producer is never blocked. Runs under TSan (label threaded).
#include "pipeline/mcap_recorder.h"

#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

using namespace needlepick;
using namespace needlepick::pipeline;

namespace {

std::filesystem::path temp_file(const std::string& name) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                    ("needlepick-recorder-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir / name;
}

const std::vector<RecordChannel> kChannels = {
    {"/a", "test.A", R"({"type":"object"})"},
    {"/b", "test.B", R"({"type":"object"})"},
};

std::shared_ptr<const std::string> payload(int i) {
  return std::make_shared<const std::string>("{\"i\":" + std::to_string(i) + "}");
}

}  // namespace

TEST_CASE("recorder: what is queued is written, by channel, and the file finished",
          "[pipeline][record]") {
  const std::filesystem::path path = temp_file("all.mcap");
  auto opened = McapRecorder::open(path, kChannels);
  REQUIRE(opened.is_ok());
  std::unique_ptr<McapRecorder> r = std::move(opened).value();
  int accepted = 0;
  for (int i = 0; i < 300; ++i) {
    if (r->record(static_cast<std::size_t>(i % 2), 1000000000ULL + static_cast<std::uint64_t>(i),
                  payload(i))) {
      ++accepted;
    }
    if (i % 50 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  CHECK_FALSE(r->record(7, 1, payload(0)));  // no such channel: dropped
  REQUIRE(r->close().is_ok());
  const RecorderStats st = r->stats();
  CHECK(st.queued == static_cast<std::uint64_t>(accepted));
  CHECK(st.written == st.queued);
  CHECK(st.dropped == 300 - static_cast<std::uint64_t>(accepted) + 1);
  REQUIRE(st.written_by_channel.size() == 2);
  CHECK(st.written_by_channel[0] + st.written_by_channel[1] == st.written);
  CHECK(st.error.empty());
  CHECK(st.bytes == std::filesystem::file_size(path));
  CHECK_FALSE(r->failed());
  // Closed: nothing more is taken, and closing again is fine.
  CHECK_FALSE(r->record(0, 2, payload(1)));
  CHECK(r->close().is_ok());
  std::filesystem::remove_all(path.parent_path());
}

TEST_CASE("recorder: a full queue drops and counts, and never blocks the producer",
          "[pipeline][record]") {
  const std::filesystem::path path = temp_file("full.mcap");
  auto opened = McapRecorder::open(path, kChannels, 1);
  REQUIRE(opened.is_ok());
  std::unique_ptr<McapRecorder> r = std::move(opened).value();
  // 2000 messages of 64 KiB offered as fast as possible through a queue of one: most are
  // dropped; every one is either written or counted.
  const auto big = std::make_shared<const std::string>(std::string(65536, 'x'));
  for (int i = 0; i < 2000; ++i) (void)r->record(0, static_cast<std::uint64_t>(i + 1), big);
  REQUIRE(r->close().is_ok());
  const RecorderStats st = r->stats();
  CHECK(st.dropped > 0);
  CHECK(st.queued + st.dropped == 2000);
  CHECK(st.written == st.queued);
  std::filesystem::remove_all(path.parent_path());
}

TEST_CASE("recorder: a failed write stops the recording and says why", "[pipeline][record]") {
  const std::filesystem::path path = temp_file("limited.mcap");
  // RLIMIT_FSIZE (with SIGXFSZ ignored) makes a write past 64 KiB fail with EFBIG, as a full
  // disk would with ENOSPC.
  rlimit saved{};
  REQUIRE(::getrlimit(RLIMIT_FSIZE, &saved) == 0);
  struct sigaction ignore {};
  struct sigaction saved_action {};
  ignore.sa_handler = SIG_IGN;
  REQUIRE(::sigaction(SIGXFSZ, &ignore, &saved_action) == 0);
  rlimit limit = saved;
  limit.rlim_cur = 64 * 1024;
  REQUIRE(::setrlimit(RLIMIT_FSIZE, &limit) == 0);

  auto opened = McapRecorder::open(path, kChannels);
  REQUIRE(opened.is_ok());
  std::unique_ptr<McapRecorder> r = std::move(opened).value();
  const auto big = std::make_shared<const std::string>(std::string(16384, 'y'));
  for (int i = 0; i < 400 && !r->failed(); ++i) {
    (void)r->record(1, static_cast<std::uint64_t>(i + 1), big);
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  const Status closed = r->close();
  ::setrlimit(RLIMIT_FSIZE, &saved);
  ::sigaction(SIGXFSZ, &saved_action, nullptr);

  CHECK_FALSE(closed.is_ok());
  CHECK(r->failed());
  const RecorderStats st = r->stats();
  CHECK_FALSE(st.error.empty());
  CHECK(closed.message() == st.error);
  CHECK(st.error.find(path.string()) != std::string::npos);
  CHECK_FALSE(r->record(0, 1, big));  // stopped: dropped
  // The unfinished file stays under its partial name (the error names it), not at `path`.
  CHECK_FALSE(std::filesystem::exists(path));
  CHECK(st.error.find(".partial") != std::string::npos);
  std::filesystem::remove_all(path.parent_path());
}

TEST_CASE("recorder: a path that cannot be created is an error naming it", "[pipeline][record]") {
  const auto opened = McapRecorder::open("/nonexistent-dir/x.mcap", kChannels);
  REQUIRE_FALSE(opened.is_ok());
  CHECK(opened.status().message().find("/nonexistent-dir/x.mcap") != std::string::npos);
}

TEST_CASE("recorder: a recording never closed leaves an earlier file at its path untouched",
          "[pipeline][record]") {
  const std::filesystem::path path = temp_file("kept.mcap");
  {
    std::FILE* f = std::fopen(path.c_str(), "wb");
    REQUIRE(f != nullptr);
    std::fputs("an earlier recording", f);
    std::fclose(f);
  }
  {
    auto opened = McapRecorder::open(path, kChannels);
    REQUIRE(opened.is_ok());
    std::unique_ptr<McapRecorder> r = std::move(opened).value();
    CHECK(r->record(0, 1, payload(1)));
    // Destroyed without close(), as when `run` fails to start after opening it.
  }
  CHECK(std::filesystem::file_size(path) == std::string("an earlier recording").size());
  for (const auto& entry : std::filesystem::directory_iterator(path.parent_path())) {
    CHECK(entry.path().extension() != ".partial");
  }
  // Closed, the new recording replaces it.
  auto opened = McapRecorder::open(path, kChannels);
  REQUIRE(opened.is_ok());
  REQUIRE(opened.value()->close().is_ok());
  CHECK(std::filesystem::file_size(path) > std::string("an earlier recording").size());
  std::filesystem::remove_all(path.parent_path());
}
