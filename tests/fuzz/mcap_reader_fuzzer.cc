// Fuzz target: the MCAP reader (record/mcap_reader.h), fed from files — a recording replayed
// with `camera.source "mcap"` or `needlepick track --mcap` may come from anywhere. Every input
// is opened twice, through its summary and by scanning (ignore_summary), with small limits so
// that a size the reader accepts is cheap. Checks the header's promises: an error is a Status
// naming the input, never a crash or a throw; a channel's schema is known; every message read
// is on a known channel; an error from next() sticks; and without a summary (everything comes
// from the opening scan) the counts and log times the reader reports are those of the messages
// it then yields.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "fuzz_check.h"
#include "record/mcap_reader.h"

namespace {

using namespace needlepick;
using namespace needlepick::record;

constexpr std::size_t kMaxMessages = 100000;

void check(const std::string& bytes, bool ignore_summary) {
  McapReaderOptions options;
  options.max_chunk_bytes = 1 << 20;
  options.max_record_bytes = 1 << 20;
  options.ignore_summary = ignore_summary;
  Result<std::unique_ptr<McapReader>> opened = McapReader::open_bytes(bytes, "fuzz.mcap", options);
  if (!opened) {
    NEEDLEPICK_FUZZ_CHECK(opened.status().message().find("'fuzz.mcap'") != std::string::npos);
    return;
  }
  McapReader& reader = **opened;
  NEEDLEPICK_FUZZ_CHECK(!ignore_summary || !reader.has_summary());
  for (const auto& [id, channel] : reader.channels()) {
    NEEDLEPICK_FUZZ_CHECK(channel.id == id);
    NEEDLEPICK_FUZZ_CHECK(channel.schema_id == 0 || reader.schemas().count(channel.schema_id));
  }
  std::map<std::uint16_t, std::vector<std::uint64_t>> seen;
  bool complete = false;
  for (std::size_t n = 0; n < kMaxMessages; ++n) {
    Result<std::optional<McapMessage>> m = reader.next();
    if (!m) {
      NEEDLEPICK_FUZZ_CHECK(!m.status().message().empty());
      const Result<std::optional<McapMessage>> again = reader.next();
      NEEDLEPICK_FUZZ_CHECK(!again.is_ok() && again.status().message() == m.status().message());
      break;
    }
    if (!m->has_value()) {
      complete = true;
      break;
    }
    NEEDLEPICK_FUZZ_CHECK(reader.channels().count((*m)->channel_id));
    seen[(*m)->channel_id].push_back((*m)->log_time_ns);
  }
  if (!complete || reader.has_summary()) return;
  for (const auto& [id, channel] : reader.channels()) {
    std::vector<std::uint64_t> times = seen[id];
    std::sort(times.begin(), times.end());
    const Result<std::uint64_t> count = reader.message_count(id);
    const Result<std::vector<std::uint64_t>> logged = reader.log_times(id);
    NEEDLEPICK_FUZZ_CHECK(count.is_ok() && *count == times.size());
    NEEDLEPICK_FUZZ_CHECK(logged.is_ok() && *logged == times);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  check(bytes, false);
  check(bytes, true);
  return 0;
}
