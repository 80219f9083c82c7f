// The MCAP writer, checked at the byte level: each file is parsed back by a small reader written
// here from the specification (https://mcap.dev/spec), which checks every structural rule the
// writer promises (magic, record walk, section order, offsets, lengths, CRCs against zlib), and
// then by an independent one, npm @mcap/core (tests/integration/mcap_reader_check.mjs).
#include "record/mcap_writer.h"
#include "support/temp_dir.h"

#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <csignal>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

using namespace needlepick;
using namespace needlepick::record;

using needlepick::testing::read_bytes;
using needlepick::testing::TempDir;

namespace {

constexpr std::string_view kMagic{"\x89MCAP0\r\n", 8};
constexpr std::uint8_t kHeader = 0x01, kFooter = 0x02, kSchema = 0x03, kChannel = 0x04,
                       kMessage = 0x05, kChunk = 0x06, kMessageIndex = 0x07, kChunkIndex = 0x08,
                       kStatistics = 0x0B, kSummaryOffset = 0x0E, kDataEnd = 0x0F;

std::uint32_t zlib_crc(std::string_view bytes) {
  return static_cast<std::uint32_t>(
      crc32_z(0, reinterpret_cast<const Bytef*>(bytes.data()), bytes.size()));
}

// Little-endian reads over a record; reading past its end throws (the test fails with it).
class Cursor {
 public:
  explicit Cursor(std::string_view bytes) : bytes_(bytes) {}
  template <typename T>
  T le() {
    need(sizeof(T));
    std::uint64_t value = 0;
    for (std::size_t i = 0; i < sizeof(T); ++i) {
      value |= std::uint64_t{static_cast<unsigned char>(bytes_[pos_ + i])} << (8 * i);
    }
    pos_ += sizeof(T);
    return static_cast<T>(value);
  }
  std::string bytes(std::size_t size) {
    need(size);
    std::string out(bytes_.substr(pos_, size));
    pos_ += size;
    return out;
  }
  std::string string() { return bytes(le<std::uint32_t>()); }
  std::string rest() { return bytes(bytes_.size() - pos_); }
  bool done() const { return pos_ == bytes_.size(); }

 private:
  void need(std::size_t size) const {
    if (size > bytes_.size() - pos_) throw std::runtime_error("record content truncated");
  }
  std::string_view bytes_;
  std::size_t pos_ = 0;
};

struct Record {
  std::uint8_t opcode;
  std::uint64_t offset;      // of the opcode, from the start of the file (or of the chunk records)
  std::uint64_t size_bytes;  // opcode, length and content
  std::string_view content;
};

// Walks `<opcode><u64 length><content>` records; they must cover `bytes` exactly.
std::vector<Record> walk_records(std::string_view bytes, std::uint64_t base_offset) {
  std::vector<Record> records;
  std::size_t pos = 0;
  while (pos < bytes.size()) {
    Cursor prefix(bytes.substr(pos));
    const auto opcode = prefix.le<std::uint8_t>();
    const auto length = prefix.le<std::uint64_t>();
    REQUIRE(length <= bytes.size() - pos - 9);
    records.push_back({opcode, base_offset + pos, 9 + length, bytes.substr(pos + 9, length)});
    pos += 9 + length;
  }
  REQUIRE(pos == bytes.size());
  return records;
}

struct Schema {
  std::uint16_t id;
  std::string name, encoding, data;
  bool operator==(const Schema&) const = default;
};
struct Channel {
  std::uint16_t id, schema_id;
  std::string topic, message_encoding;
  std::map<std::string, std::string> metadata;
  bool operator==(const Channel&) const = default;
};
struct Message {
  std::uint16_t channel_id;
  std::uint32_t sequence;
  std::uint64_t log_time_ns, publish_time_ns;
  std::string data;
  std::size_t chunk = 0;                    // index of the chunk holding it
  std::uint64_t offset_in_chunk_bytes = 0;  // of its record in the chunk's records
};
struct Chunk {
  std::uint64_t offset, size_bytes;
  std::uint64_t message_start_time_ns, message_end_time_ns, uncompressed_size;
  std::string compression;
  std::uint64_t records_size_bytes;
  std::vector<std::size_t> messages;  // indexes into McapFile::messages
};
struct MessageIndex {
  std::uint64_t offset, size_bytes;
  std::uint16_t channel_id;
  std::vector<std::pair<std::uint64_t, std::uint64_t>> entries;  // (log time, offset in chunk)
};
struct ChunkIndex {
  std::uint64_t message_start_time_ns, message_end_time_ns, chunk_start_offset, chunk_length;
  std::map<std::uint16_t, std::uint64_t> message_index_offsets;
  std::uint64_t message_index_length;
  std::string compression;
  std::uint64_t compressed_size, uncompressed_size;
};
struct Statistics {
  std::uint64_t message_count;
  std::uint16_t schema_count;
  std::uint32_t channel_count, attachment_count, metadata_count, chunk_count;
  std::uint64_t message_start_time_ns, message_end_time_ns;
  std::map<std::uint16_t, std::uint64_t> channel_message_counts;
};
struct SummaryOffset {
  std::uint8_t group_opcode;
  std::uint64_t group_start, group_length;
};

struct McapFile {
  std::string profile, library;
  std::vector<Schema> schemas, summary_schemas;
  std::vector<Channel> channels, summary_channels;
  std::vector<Message> messages;  // in file order
  std::vector<Chunk> chunks;
  std::vector<std::vector<MessageIndex>> message_indexes;  // the ones after each chunk
  std::vector<ChunkIndex> chunk_indexes;
  std::optional<Statistics> statistics;
  std::vector<SummaryOffset> summary_offsets;
  std::uint64_t summary_start = 0, summary_offset_start = 0, size_bytes = 0;
  std::vector<std::uint8_t> summary_opcodes;  // the summary's records in order
};

std::map<std::uint16_t, std::uint64_t> parse_map_u16_u64(Cursor& c) {
  const std::string bytes = c.string();  // the Cursor views it: keep it alive
  Cursor entries(bytes);
  std::map<std::uint16_t, std::uint64_t> map;
  while (!entries.done()) {
    const auto key = entries.le<std::uint16_t>();
    CHECK(map.count(key) == 0);
    map[key] = entries.le<std::uint64_t>();
  }
  return map;
}

Schema parse_schema(std::string_view content) {
  Cursor c(content);
  Schema s{c.le<std::uint16_t>(), c.string(), c.string(), c.string()};
  CHECK(c.done());
  CHECK(s.id != 0);
  return s;
}

Channel parse_channel(std::string_view content) {
  Cursor c(content);
  Channel ch{c.le<std::uint16_t>(), c.le<std::uint16_t>(), c.string(), c.string(), {}};
  const std::string metadata_bytes = c.string();
  Cursor metadata(metadata_bytes);
  while (!metadata.done()) {
    std::string key = metadata.string();
    ch.metadata[key] = metadata.string();
  }
  CHECK(c.done());
  return ch;
}

// Parses an MCAP file and checks every rule of the format the writer relies on; the test cases
// then check the contents.
McapFile parse_mcap(const std::filesystem::path& path) {
  McapFile f;
  const std::string file_bytes = read_bytes(path);
  const std::string_view bytes = file_bytes;
  f.size_bytes = bytes.size();
  REQUIRE(bytes.size() >= 2 * kMagic.size());
  REQUIRE(bytes.substr(0, kMagic.size()) == kMagic);
  REQUIRE(bytes.substr(bytes.size() - kMagic.size()) == kMagic);
  const std::vector<Record> records =
      walk_records(bytes.substr(kMagic.size(), bytes.size() - 2 * kMagic.size()), kMagic.size());
  REQUIRE(records.size() >= 3);

  REQUIRE(records.front().opcode == kHeader);
  {
    Cursor c(records.front().content);
    f.profile = c.string();
    f.library = c.string();
    CHECK(c.done());
  }

  // Data section: Schema, Channel, Chunk and Message Index records, then Data End.
  std::size_t i = 1;
  std::set<std::uint16_t> schema_ids, channel_ids;
  for (; i < records.size() && records[i].opcode != kDataEnd; ++i) {
    const Record& r = records[i];
    INFO("data section record " << i << " opcode " << int{r.opcode} << " at " << r.offset);
    switch (r.opcode) {
      case kSchema:
        f.schemas.push_back(parse_schema(r.content));
        CHECK(schema_ids.insert(f.schemas.back().id).second);
        break;
      case kChannel: {
        f.channels.push_back(parse_channel(r.content));
        const Channel& ch = f.channels.back();
        CHECK(channel_ids.insert(ch.id).second);
        CHECK((ch.schema_id == 0 || schema_ids.count(ch.schema_id) == 1));  // schema first
        break;
      }
      case kChunk: {
        Cursor c(r.content);
        Chunk chunk{};
        chunk.offset = r.offset;
        chunk.size_bytes = r.size_bytes;
        chunk.message_start_time_ns = c.le<std::uint64_t>();
        chunk.message_end_time_ns = c.le<std::uint64_t>();
        chunk.uncompressed_size = c.le<std::uint64_t>();
        const auto uncompressed_crc = c.le<std::uint32_t>();
        chunk.compression = c.string();
        const std::string chunk_records = c.bytes(c.le<std::uint64_t>());
        CHECK(c.done());
        chunk.records_size_bytes = chunk_records.size();
        CHECK(chunk.compression.empty());
        CHECK(chunk.uncompressed_size == chunk_records.size());
        CHECK(uncompressed_crc == zlib_crc(chunk_records));
        std::uint64_t min_ns = UINT64_MAX, max_ns = 0;
        for (const Record& m : walk_records(chunk_records, 0)) {
          REQUIRE(m.opcode == kMessage);
          Cursor mc(m.content);
          Message msg{mc.le<std::uint16_t>(), mc.le<std::uint32_t>(), mc.le<std::uint64_t>(),
                      mc.le<std::uint64_t>(), mc.rest()};
          msg.chunk = f.chunks.size();
          msg.offset_in_chunk_bytes = m.offset;
          CHECK(channel_ids.count(msg.channel_id) == 1);  // its Channel came earlier
          min_ns = std::min(min_ns, msg.log_time_ns);
          max_ns = std::max(max_ns, msg.log_time_ns);
          chunk.messages.push_back(f.messages.size());
          f.messages.push_back(std::move(msg));
        }
        CHECK_FALSE(chunk.messages.empty());  // this writer writes no empty chunk
        CHECK(chunk.message_start_time_ns == min_ns);
        CHECK(chunk.message_end_time_ns == max_ns);
        f.chunks.push_back(std::move(chunk));
        f.message_indexes.emplace_back();
        break;
      }
      case kMessageIndex: {
        // Only in the run of Message Indexes right after a chunk.
        REQUIRE_FALSE(f.chunks.empty());
        CHECK((records[i - 1].opcode == kChunk || records[i - 1].opcode == kMessageIndex));
        Cursor c(r.content);
        MessageIndex index{r.offset, r.size_bytes, c.le<std::uint16_t>(), {}};
        const std::string entry_bytes = c.string();
        Cursor entries(entry_bytes);
        while (!entries.done()) {
          const auto log_time_ns = entries.le<std::uint64_t>();
          index.entries.emplace_back(log_time_ns, entries.le<std::uint64_t>());
        }
        CHECK(c.done());
        f.message_indexes.back().push_back(std::move(index));
        break;
      }
      default:
        FAIL("record opcode " << int{r.opcode} << " not expected in the data section");
    }
  }
  REQUIRE(i < records.size());
  {
    // Data End: CRC-32 of every byte from the start of the file up to the Data End record.
    Cursor c(records[i].content);
    const auto data_section_crc = c.le<std::uint32_t>();
    CHECK(c.done());
    CHECK(data_section_crc != 0);
    CHECK(data_section_crc == zlib_crc(bytes.substr(0, records[i].offset)));
  }
  ++i;

  // Summary section: grouped by opcode.
  const std::size_t summary_begin = i;
  std::map<std::uint8_t, std::pair<std::uint64_t, std::uint64_t>> groups;  // start, length
  for (; i < records.size() && records[i].opcode != kSummaryOffset && records[i].opcode != kFooter;
       ++i) {
    const Record& r = records[i];
    INFO("summary record " << i << " opcode " << int{r.opcode} << " at " << r.offset);
    if (groups.count(r.opcode) == 1) {
      CHECK(records[i - 1].opcode == r.opcode);  // a group is contiguous
      groups[r.opcode].second += r.size_bytes;
    } else {
      groups[r.opcode] = {r.offset, r.size_bytes};
    }
    f.summary_opcodes.push_back(r.opcode);
    Cursor c(r.content);
    switch (r.opcode) {
      case kSchema:
        f.summary_schemas.push_back(parse_schema(r.content));
        break;
      case kChannel:
        f.summary_channels.push_back(parse_channel(r.content));
        break;
      case kStatistics: {
        CHECK_FALSE(f.statistics.has_value());  // at most one
        Statistics s{};
        s.message_count = c.le<std::uint64_t>();
        s.schema_count = c.le<std::uint16_t>();
        s.channel_count = c.le<std::uint32_t>();
        s.attachment_count = c.le<std::uint32_t>();
        s.metadata_count = c.le<std::uint32_t>();
        s.chunk_count = c.le<std::uint32_t>();
        s.message_start_time_ns = c.le<std::uint64_t>();
        s.message_end_time_ns = c.le<std::uint64_t>();
        s.channel_message_counts = parse_map_u16_u64(c);
        CHECK(c.done());
        // Channels must precede a Statistics record with channel message counts.
        CHECK(f.summary_channels.size() == f.channels.size());
        f.statistics = s;
        break;
      }
      case kChunkIndex: {
        ChunkIndex ci{};
        ci.message_start_time_ns = c.le<std::uint64_t>();
        ci.message_end_time_ns = c.le<std::uint64_t>();
        ci.chunk_start_offset = c.le<std::uint64_t>();
        ci.chunk_length = c.le<std::uint64_t>();
        ci.message_index_offsets = parse_map_u16_u64(c);
        ci.message_index_length = c.le<std::uint64_t>();
        ci.compression = c.string();
        ci.compressed_size = c.le<std::uint64_t>();
        ci.uncompressed_size = c.le<std::uint64_t>();
        CHECK(c.done());
        f.chunk_indexes.push_back(std::move(ci));
        break;
      }
      default:
        FAIL("record opcode " << int{r.opcode} << " not expected in the summary section");
    }
  }
  const std::size_t summary_end = i;
  for (; i < records.size() && records[i].opcode == kSummaryOffset; ++i) {
    Cursor c(records[i].content);
    f.summary_offsets.push_back(
        {c.le<std::uint8_t>(), c.le<std::uint64_t>(), c.le<std::uint64_t>()});
    CHECK(c.done());
  }
  REQUIRE(i == records.size() - 1);  // then the Footer, last

  // Footer: offsets of the two sections, and the CRC from the summary's start through
  // summary_offset_start.
  const Record& footer = records.back();
  REQUIRE(footer.content.size() == 20);
  Cursor c(footer.content);
  f.summary_start = c.le<std::uint64_t>();
  f.summary_offset_start = c.le<std::uint64_t>();
  const auto summary_crc = c.le<std::uint32_t>();
  CHECK(f.summary_start ==
        (summary_begin < summary_end ? records[summary_begin].offset : std::uint64_t{0}));
  CHECK(f.summary_offset_start ==
        (summary_end < records.size() - 1 ? records[summary_end].offset : std::uint64_t{0}));
  REQUIRE(f.summary_start != 0);
  CHECK(summary_crc ==
        zlib_crc(bytes.substr(f.summary_start, footer.offset + 1 + 8 + 8 + 8 - f.summary_start)));

  // Summary Offsets: one per group, pointing at it exactly.
  CHECK(f.summary_offsets.size() == groups.size());
  for (const SummaryOffset& so : f.summary_offsets) {
    INFO("summary offset for opcode " << int{so.group_opcode});
    REQUIRE(groups.count(so.group_opcode) == 1);
    CHECK(so.group_start == groups[so.group_opcode].first);
    CHECK(so.group_length == groups[so.group_opcode].second);
  }

  // The summary repeats the data section's Schemas and Channels.
  CHECK(f.summary_schemas == f.schemas);
  CHECK(f.summary_channels == f.channels);

  // Message Indexes: one per channel with messages in the chunk, each entry pointing at a
  // message of that channel with that log time, every message indexed once.
  REQUIRE(f.message_indexes.size() == f.chunks.size());
  for (std::size_t k = 0; k < f.chunks.size(); ++k) {
    INFO("chunk " << k);
    const Chunk& chunk = f.chunks[k];
    std::map<std::uint64_t, const Message*> by_offset;
    std::map<std::uint16_t, std::size_t> per_channel;
    for (std::size_t m : chunk.messages) {
      by_offset[f.messages[m].offset_in_chunk_bytes] = &f.messages[m];
      ++per_channel[f.messages[m].channel_id];
    }
    std::set<std::uint64_t> indexed_offsets;
    std::set<std::uint16_t> indexed_channels;
    for (const MessageIndex& index : f.message_indexes[k]) {
      CHECK(indexed_channels.insert(index.channel_id).second);
      CHECK(index.entries.size() == per_channel[index.channel_id]);
      for (const auto& [log_time_ns, offset] : index.entries) {
        REQUIRE(by_offset.count(offset) == 1);
        CHECK(by_offset[offset]->channel_id == index.channel_id);
        CHECK(by_offset[offset]->log_time_ns == log_time_ns);
        CHECK(indexed_offsets.insert(offset).second);
      }
    }
    CHECK(indexed_channels.size() == per_channel.size());
    CHECK(indexed_offsets.size() == chunk.messages.size());
  }

  // Chunk Indexes: one per chunk, in order, locating it and its Message Indexes.
  REQUIRE(f.chunk_indexes.size() == f.chunks.size());
  for (std::size_t k = 0; k < f.chunks.size(); ++k) {
    INFO("chunk index " << k);
    const ChunkIndex& ci = f.chunk_indexes[k];
    const Chunk& chunk = f.chunks[k];
    CHECK(ci.chunk_start_offset == chunk.offset);
    CHECK(ci.chunk_length == chunk.size_bytes);
    CHECK(ci.message_start_time_ns == chunk.message_start_time_ns);
    CHECK(ci.message_end_time_ns == chunk.message_end_time_ns);
    CHECK(ci.compression == chunk.compression);
    CHECK(ci.compressed_size == chunk.records_size_bytes);
    CHECK(ci.uncompressed_size == chunk.uncompressed_size);
    std::map<std::uint16_t, std::uint64_t> offsets;
    std::uint64_t length = 0;
    for (const MessageIndex& index : f.message_indexes[k]) {
      offsets[index.channel_id] = index.offset;
      length += index.size_bytes;
    }
    CHECK(ci.message_index_offsets == offsets);
    CHECK(ci.message_index_length == length);
    if (!f.message_indexes[k].empty()) {
      CHECK(f.message_indexes[k].front().offset == chunk.offset + chunk.size_bytes);
    }
  }

  // Statistics: what the file holds.
  REQUIRE(f.statistics.has_value());
  const Statistics& s = *f.statistics;
  CHECK(s.message_count == f.messages.size());
  CHECK(s.schema_count == f.schemas.size());
  CHECK(s.channel_count == f.channels.size());
  CHECK(s.attachment_count == 0);
  CHECK(s.metadata_count == 0);
  CHECK(s.chunk_count == f.chunks.size());
  std::map<std::uint16_t, std::uint64_t> counts;
  for (const Channel& ch : f.channels) counts[ch.id] = 0;
  std::uint64_t min_ns = f.messages.empty() ? 0 : UINT64_MAX, max_ns = 0;
  for (const Message& m : f.messages) {
    ++counts[m.channel_id];
    min_ns = std::min(min_ns, m.log_time_ns);
    max_ns = std::max(max_ns, m.log_time_ns);
  }
  CHECK(s.channel_message_counts == counts);
  CHECK(s.message_start_time_ns == min_ns);
  CHECK(s.message_end_time_ns == max_ns);
  return f;
}

struct Written {
  std::uint16_t channel_id;
  std::uint32_t sequence;
  std::uint64_t log_time_ns, publish_time_ns;
  std::string data;
};

void check_messages(const McapFile& f, const std::vector<Written>& written) {
  REQUIRE(f.messages.size() == written.size());
  for (std::size_t i = 0; i < written.size(); ++i) {
    INFO("message " << i);
    CHECK(f.messages[i].channel_id == written[i].channel_id);
    CHECK(f.messages[i].sequence == written[i].sequence);
    CHECK(f.messages[i].log_time_ns == written[i].log_time_ns);
    CHECK(f.messages[i].publish_time_ns == written[i].publish_time_ns);
    CHECK(f.messages[i].data == written[i].data);
  }
}

// Limits the size of any file this process writes (RLIMIT_FSIZE), with SIGXFSZ ignored so that
// a write beyond it fails with EFBIG as on a full disk instead of killing the process.
class FileSizeLimit {
 public:
  explicit FileSizeLimit(rlim_t limit_bytes) {
    REQUIRE(::getrlimit(RLIMIT_FSIZE, &saved_) == 0);
    struct sigaction ignore {};
    ignore.sa_handler = SIG_IGN;
    REQUIRE(::sigaction(SIGXFSZ, &ignore, &saved_action_) == 0);
    rlimit limit = saved_;
    limit.rlim_cur = limit_bytes;
    REQUIRE(::setrlimit(RLIMIT_FSIZE, &limit) == 0);
  }
  ~FileSizeLimit() {
    ::setrlimit(RLIMIT_FSIZE, &saved_);
    ::sigaction(SIGXFSZ, &saved_action_, nullptr);
  }
  FileSizeLimit(const FileSizeLimit&) = delete;
  FileSizeLimit& operator=(const FileSizeLimit&) = delete;

 private:
  rlimit saved_{};
  struct sigaction saved_action_ {};
};

bool contains(const std::string& text, std::string_view part) {
  return text.find(part) != std::string::npos;
}

}  // namespace

TEST_CASE("mcap writer: a small file parses back byte by byte", "[record][mcap]") {
  TempDir dir("mcap_writer_test");
  const auto path = dir / "small.mcap";
  McapWriter writer;
  CHECK_FALSE(writer.is_open());
  McapWriterOptions options;
  options.profile = "x-needlepick";
  options.library = "needlepick-test";
  REQUIRE(writer.open(path, options));
  CHECK(writer.is_open());

  const auto schema = writer.add_schema("needlepick.Test", "jsonschema", R"({"type":"object"})");
  REQUIRE(schema);
  CHECK(*schema == 1);
  const auto joints = writer.add_channel(*schema, "/robot/joints", "json", {{"frame", "R"}});
  const auto raw = writer.add_channel(0, "/raw", "x-bytes");
  REQUIRE(joints);
  REQUIRE(raw);
  CHECK(*joints == 0);
  CHECK(*raw == 1);

  // Log times out of order (as when sources are merged): bounds are min and max, not first/last.
  const std::vector<Written> written = {
      {*joints, 7, 2'000'000'000, 1'999'000'000, R"({"q":[0.1,0.2]})"},
      {*raw, 0, 1'000'000'000, 1'000'000'000, std::string("\x00\x01\xff", 3)},
      {*joints, 8, 3'000'000'000, 3'000'000'000, R"({"q":[0.3]})"},
      {*raw, 1, 1'500'000'000, 1'400'000'000, ""},
      {*joints, 9, 2'500'000'000, 2'500'000'000, "{}"},
  };
  for (const Written& m : written) {
    REQUIRE(
        writer.write_message(m.channel_id, m.sequence, m.log_time_ns, m.publish_time_ns, m.data));
  }
  CHECK(writer.stats().messages == 5);
  CHECK(writer.stats().chunks == 0);  // still in the open chunk
  REQUIRE(writer.close());
  CHECK_FALSE(writer.is_open());

  const McapFile f = parse_mcap(path);
  CHECK(f.profile == "x-needlepick");
  CHECK(f.library == "needlepick-test");
  REQUIRE(f.schemas.size() == 1);
  CHECK(f.schemas[0] == Schema{1, "needlepick.Test", "jsonschema", R"({"type":"object"})"});
  REQUIRE(f.channels.size() == 2);
  CHECK(f.channels[0] == Channel{0, 1, "/robot/joints", "json", {{"frame", "R"}}});
  CHECK(f.channels[1] == Channel{1, 0, "/raw", "x-bytes", {}});
  check_messages(f, written);
  REQUIRE(f.chunks.size() == 1);
  CHECK(f.chunks[0].message_start_time_ns == 1'000'000'000);
  CHECK(f.chunks[0].message_end_time_ns == 3'000'000'000);
  CHECK(f.message_indexes[0].size() == 2);
  CHECK(f.statistics->message_start_time_ns == 1'000'000'000);
  CHECK(f.statistics->message_end_time_ns == 3'000'000'000);
  CHECK(f.statistics->channel_message_counts ==
        std::map<std::uint16_t, std::uint64_t>{{0, 3}, {1, 2}});
  // The summary in the order written: Schemas, Channels, Statistics, Chunk Indexes.
  CHECK(f.summary_opcodes ==
        std::vector<std::uint8_t>{kSchema, kChannel, kChannel, kStatistics, kChunkIndex});
  CHECK(f.summary_offsets.size() == 4);
  CHECK(writer.stats().chunks == 1);
  CHECK(writer.stats().bytes == f.size_bytes);
  CHECK(writer.stats().bytes == std::filesystem::file_size(path));
}

TEST_CASE("mcap writer: small chunks split the messages over several chunks", "[record][mcap]") {
  TempDir dir("mcap_writer_test");
  const auto path = dir / "chunks.mcap";
  McapWriterOptions options;
  options.chunk_size_bytes = 300;
  McapWriter writer;
  REQUIRE(writer.open(path, options));
  const auto a = writer.add_channel(0, "/a", "json");
  REQUIRE(a);

  std::vector<Written> written;
  for (std::uint32_t i = 0; i < 60; ++i) {
    // A channel added in the middle of the recording, between chunks.
    if (i == 20) REQUIRE(writer.add_channel(0, "/b", "json"));
    const std::uint16_t channel = (i >= 20 && i % 3 == 0) ? 1 : 0;
    // Log times zig-zag inside each chunk.
    const std::uint64_t log_time_ns = 1'000'000'000ULL * i + (i % 2 == 0 ? 500'000'000ULL : 0);
    written.push_back({channel, i, log_time_ns, log_time_ns, "{\"i\":" + std::to_string(i) + "}"});
  }
  // One message larger than a whole chunk, with the earliest log time of all.
  written.push_back({0, 60, 5, 5, "{\"big\":\"" + std::string(1000, 'x') + "\"}"});
  for (const Written& m : written) {
    REQUIRE(
        writer.write_message(m.channel_id, m.sequence, m.log_time_ns, m.publish_time_ns, m.data));
  }
  REQUIRE(writer.close());

  const McapFile f = parse_mcap(path);
  check_messages(f, written);
  REQUIRE(f.chunks.size() > 5);
  CHECK(writer.stats().chunks == f.chunks.size());
  // A chunk is closed as soon as its records exceed chunk_size_bytes, not before.
  for (std::size_t k = 0; k + 1 < f.chunks.size(); ++k) {
    INFO("chunk " << k);
    const Chunk& chunk = f.chunks[k];
    CHECK(chunk.records_size_bytes > options.chunk_size_bytes);
    const Message& last = f.messages[chunk.messages.back()];
    CHECK(last.offset_in_chunk_bytes <= options.chunk_size_bytes);
  }
  // The big message closed the last chunk at once (close() had nothing left to write), and sets
  // the file's start time.
  CHECK(f.chunks.back().records_size_bytes > options.chunk_size_bytes);
  CHECK(f.messages[f.chunks.back().messages.back()].sequence == 60);
  CHECK(f.chunks.back().message_start_time_ns == 5);
  CHECK(f.statistics->message_start_time_ns == 5);
  CHECK(f.statistics->message_end_time_ns == 59'000'000'000ULL);
  // The channel added mid-recording sits in the data section between chunks.
  REQUIRE(f.channels.size() == 2);
  CHECK(f.channels[1].topic == "/b");
}

TEST_CASE("mcap writer: a file without messages is valid", "[record][mcap]") {
  TempDir dir("mcap_writer_test");
  SECTION("nothing at all") {
    McapWriter writer;
    REQUIRE(writer.open(dir / "empty.mcap"));
    REQUIRE(writer.close());
    const McapFile f = parse_mcap(dir / "empty.mcap");
    CHECK(f.library == "needlepick");
    CHECK(f.profile.empty());
    CHECK(f.chunks.empty());
    CHECK(f.statistics->message_count == 0);
    CHECK(f.statistics->message_start_time_ns == 0);
    CHECK(f.statistics->message_end_time_ns == 0);
    CHECK(f.summary_opcodes == std::vector<std::uint8_t>{kStatistics});
  }
  SECTION("a schema and a channel") {
    McapWriter writer;
    REQUIRE(writer.open(dir / "channels.mcap"));
    const auto schema = writer.add_schema("s", "jsonschema", "{}");
    REQUIRE(schema);
    REQUIRE(writer.add_channel(*schema, "/quiet", "json"));
    REQUIRE(writer.close());
    const McapFile f = parse_mcap(dir / "channels.mcap");
    CHECK(f.chunks.empty());
    CHECK(f.statistics->channel_message_counts == std::map<std::uint16_t, std::uint64_t>{{0, 0}});
    CHECK(f.summary_opcodes == std::vector<std::uint8_t>{kSchema, kChannel, kStatistics});
  }
}

TEST_CASE("mcap writer: an unwritable path is an error naming it", "[record][mcap]") {
  TempDir dir("mcap_writer_test");
  const auto path = dir / "no_such_dir" / "x.mcap";
  McapWriter writer;
  const Status status = writer.open(path);
  REQUIRE_FALSE(status);
  CHECK(status.code() == StatusCode::kUnavailable);
  CHECK(contains(status.message(), path.string()));
  CHECK(contains(status.message(), "No such file or directory"));
  CHECK_FALSE(writer.is_open());
  // Not open: every call says so; close has nothing to do.
  CHECK(writer.add_schema("s", "", "").status().code() == StatusCode::kFailedPrecondition);
  CHECK(writer.write_message(0, 0, 0, 0, "").code() == StatusCode::kFailedPrecondition);
  CHECK(writer.close());
}

TEST_CASE("mcap writer: a full disk at open is an error naming the file", "[record][mcap]") {
  if (!std::filesystem::exists("/dev/full")) {
    WARN("no /dev/full: skipped");
    return;
  }
  McapWriter writer;
  const Status status = writer.open("/dev/full");
  REQUIRE_FALSE(status);
  CHECK(contains(status.message(), "/dev/full"));
  CHECK(contains(status.message(), "No space left on device"));
  CHECK_FALSE(writer.is_open());
}

TEST_CASE("mcap writer: a failed write fails the writer for good", "[record][mcap]") {
  TempDir dir("mcap_writer_test");
  const auto path = dir / "limited.mcap";
  McapWriterOptions options;
  options.chunk_size_bytes = 16 * 1024;
  McapWriter writer;
  REQUIRE(writer.open(path, options));
  const auto channel = writer.add_channel(0, "/x", "json");
  REQUIRE(channel);
  Status failure;
  {
    // The disk "fills up" at 256 KiB.
    FileSizeLimit limit(256 * 1024);
    const std::string payload(4096, 'x');
    for (std::uint32_t i = 0; i < 1000 && failure.is_ok(); ++i) {
      failure = writer.write_message(*channel, i, i, i, payload);
    }
  }
  REQUIRE_FALSE(failure);
  CHECK(failure.code() == StatusCode::kUnavailable);
  CHECK(contains(failure.message(), path.string()));
  CHECK(contains(failure.message(), "File too large"));
  // Every later call returns that same error, close included (which still releases the file).
  const Status again = writer.write_message(*channel, 0, 0, 0, "{}");
  CHECK(again.message() == failure.message());
  CHECK(writer.add_channel(0, "/y", "json").status().message() == failure.message());
  CHECK(writer.add_schema("s", "", "").status().message() == failure.message());
  CHECK(writer.close().message() == failure.message());
  CHECK_FALSE(writer.is_open());
  CHECK(writer.close().message() == failure.message());
  CHECK(writer.write_message(*channel, 0, 0, 0, "{}").message() == failure.message());
}

TEST_CASE("mcap writer: misuse is reported and leaves the writer usable", "[record][mcap]") {
  TempDir dir("mcap_writer_test");
  const auto path = dir / "misuse.mcap";
  McapWriter writer;
  CHECK(writer.close());  // never opened: nothing to do
  REQUIRE(writer.open(path));
  CHECK(writer.open(path).code() == StatusCode::kFailedPrecondition);

  const Status unknown_channel = writer.write_message(3, 0, 0, 0, "{}");
  CHECK(unknown_channel.code() == StatusCode::kInvalidArgument);
  CHECK(contains(unknown_channel.message(), "channel id 3"));
  CHECK(writer.add_channel(2, "/t", "json").status().code() == StatusCode::kInvalidArgument);

  const auto channel = writer.add_channel(0, "/t", "json");
  REQUIRE(channel);
  REQUIRE(writer.write_message(*channel, 1, 10, 10, "{}"));
  REQUIRE(writer.close());
  CHECK(writer.close());  // twice is fine
  const Status after_close = writer.write_message(*channel, 2, 20, 20, "{}");
  CHECK(after_close.code() == StatusCode::kFailedPrecondition);
  CHECK(contains(after_close.message(), path.string()));
  CHECK(writer.add_schema("s", "", "").status().code() == StatusCode::kFailedPrecondition);
  CHECK(writer.add_channel(0, "/u", "json").status().code() == StatusCode::kFailedPrecondition);

  const McapFile f = parse_mcap(path);
  REQUIRE(f.messages.size() == 1);
  CHECK(f.messages[0].sequence == 1);

  // A closed writer can write a new file.
  const auto second = dir / "second.mcap";
  REQUIRE(writer.open(second));
  const auto other = writer.add_channel(0, "/other", "json");
  REQUIRE(other);
  CHECK(*other == 0);
  REQUIRE(writer.write_message(*other, 0, 5, 5, "{}"));
  REQUIRE(writer.close());
  const McapFile g = parse_mcap(second);
  REQUIRE(g.channels.size() == 1);
  CHECK(g.channels[0].topic == "/other");
  CHECK(g.messages.size() == 1);
}

TEST_CASE("mcap writer: the destructor finishes the file", "[record][mcap]") {
  TempDir dir("mcap_writer_test");
  const auto path = dir / "destructor.mcap";
  {
    McapWriter writer;
    REQUIRE(writer.open(path));
    const auto channel = writer.add_channel(0, "/t", "json");
    REQUIRE(channel);
    for (std::uint32_t i = 0; i < 10; ++i) {
      REQUIRE(writer.write_message(*channel, i, 100 - i, 100 - i, "{}"));
    }
  }
  const McapFile f = parse_mcap(path);
  CHECK(f.messages.size() == 10);
  CHECK(f.statistics->message_start_time_ns == 91);
  CHECK(f.statistics->message_end_time_ns == 100);
}

TEST_CASE("mcap writer: npm @mcap/core reads the file (independent reader)", "[record][mcap]") {
  const std::filesystem::path node = "/usr/bin/node";
  if (!std::filesystem::exists(node)) {
    WARN("no " << node << ": the independent reader check is skipped");
    return;
  }
  TempDir dir("mcap_writer_test");
  const auto path = dir / "recording.mcap";
  McapWriterOptions options;
  options.chunk_size_bytes = 2048;
  McapWriter writer;
  REQUIRE(writer.open(path, options));
  const nlohmann::json joints_schema = {{"type", "object"},
                                        {"properties", {{"q", {{"type", "array"}}}}}};
  const nlohmann::json task_schema = {{"type", "object"},
                                      {"properties", {{"state", {{"type", "string"}}}}}};
  const auto joints =
      writer.add_schema("needlepick.RobotState", "jsonschema", joints_schema.dump());
  const auto task = writer.add_schema("needlepick.Task", "jsonschema", task_schema.dump());
  REQUIRE(joints);
  REQUIRE(task);
  const auto left = writer.add_channel(*joints, "/robot/joints", "json");
  const auto right = writer.add_channel(*joints, "/robot/joints_commanded", "json");
  const auto state = writer.add_channel(*task, "/task/state", "json", {{"rate_hz", "10"}});
  REQUIRE(left);
  REQUIRE(right);
  REQUIRE(state);

  std::map<std::string, int> expected;
  const std::uint64_t t0_ns = 1'766'000'000'000'000'000ULL;
  for (std::uint32_t i = 0; i < 200; ++i) {
    // Log times mostly increasing, with every 7th message stamped 3 ms late.
    const std::uint64_t log_time_ns = t0_ns + 1'000'000ULL * i - (i % 7 == 0 ? 3'000'000ULL : 0);
    if (i % 10 == 0) {
      const nlohmann::json payload = {{"state", i % 20 == 0 ? "TRACK" : "GRASP"}, {"i", i}};
      REQUIRE(writer.write_message(*state, i, log_time_ns, log_time_ns, payload.dump()));
      ++expected["/task/state"];
    } else {
      const bool commanded = i % 2 == 1;
      const nlohmann::json payload = {{"q", {0.001 * i, -0.002 * i, 0.5, 0.0, 0.1, 1.0}}};
      REQUIRE(writer.write_message(commanded ? *right : *left, i, log_time_ns, log_time_ns + 7,
                                   payload.dump()));
      ++expected[commanded ? "/robot/joints_commanded" : "/robot/joints"];
    }
  }
  REQUIRE(writer.close());
  const McapFile f = parse_mcap(path);
  REQUIRE(f.chunks.size() >= 3);
  CHECK(f.messages.size() == 200);

  const auto expect_path = dir / "expect.json";
  std::ofstream(expect_path) << nlohmann::json(expected).dump();
  const auto output_path = dir / "output.txt";
  const std::string command = node.string() + " '" + NEEDLEPICK_MCAP_CHECK + "' '" + path.string() +
                              "' --expect-json '" + expect_path.string() + "' > '" +
                              output_path.string() + "' 2>&1";
  const int result = std::system(command.c_str());
  const std::string output = read_bytes(output_path);
  INFO(command);
  INFO(output);
  REQUIRE(WIFEXITED(result));
  CHECK(WEXITSTATUS(result) == 0);
  const nlohmann::json report = nlohmann::json::parse(output);
  CHECK(report["ok"] == true);
  CHECK(report["chunks"] == f.chunks.size());
  CHECK(report["channels"]["/task/state"]["schema"] == "needlepick.Task");
  CHECK(report["channels"]["/robot/joints"]["schema"] == "needlepick.RobotState");
  CHECK(report["channels"]["/robot/joints"]["encoding"] == "json");
  CHECK(report["channels"]["/robot/joints"]["monotonic"] == false);  // the late stamps
  CHECK(report["statistics"]["messageCount"] == 200);
}
