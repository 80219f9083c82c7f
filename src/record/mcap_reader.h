// A reader of MCAP files (https://mcap.dev/spec), implemented from the published specification
// (as McapWriter is: Debian 12 packages no C++ MCAP library). It reads the files of our writer
// and of other writers: messages in chunks (uncompressed, zstd or lz4) or outside them, Schema and
// Channel records anywhere in the data section, records of kinds it does not know skipped.
//
// With a complete file (trailing magic, Footer, summary) it uses the summary: Schemas, Channels
// and Statistics from there, and the Chunk Indexes to visit only the chunks that hold the
// channels asked for. A file without summary — a recording that stopped without closing its
// file — is scanned once, record by record, when opened, and read up to its last complete record.
//
// Every length is checked against the bytes that hold it before anything is allocated, and no
// buffer grows beyond McapReaderOptions' limits. CRCs are checked where the file gives them (a
// chunk's uncompressed_crc, the summary_crc, the data_section_crc). Bad input is a Status naming
// the file, what was wrong and its byte offset; the reader never throws and never aborts.
//
// Not thread-safe: one thread owns a reader.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace needlepick::record {

namespace mcap {
enum class Opcode : std::uint8_t;  // record/mcap_format.h
struct ChunkIndex;                 // record/mcap_records.h
}  // namespace mcap

struct McapReaderOptions {
  /// Largest Chunk record (its content as stored) and largest decompressed chunk held in
  /// memory; a file with a bigger one is refused. Unit: bytes. Default 256 MiB.
  std::uint64_t max_chunk_bytes = std::uint64_t{256} << 20;
  /// Largest record outside chunks (a Message or Attachment in the data section) and largest
  /// summary section read. Unit: bytes. Default 256 MiB.
  std::uint64_t max_record_bytes = std::uint64_t{256} << 20;
  /// Ignore the summary and scan the data section as for a file without one. Default false.
  bool ignore_summary = false;
  /// Check Data End's data_section_crc when it is not 0. With a summary this reads the whole
  /// data section once when opening. Default true.
  bool check_data_crc = true;
};

struct McapSchema {
  std::uint16_t id = 0;
  std::string name;
  std::string encoding;
  std::string data;
};

struct McapChannel {
  std::uint16_t id = 0;
  std::uint16_t schema_id = 0;  // 0: no schema
  std::string topic;
  std::string message_encoding;
  std::map<std::string, std::string> metadata;
};

struct McapMessage {
  std::uint16_t channel_id = 0;
  std::uint32_t sequence = 0;
  std::uint64_t log_time_ns = 0;  // ns since the writer's epoch
  std::uint64_t publish_time_ns = 0;
  std::string data;
  /// Offset of the Message record: in the file, or (in a chunk) from the start of the chunk's
  /// decompressed records. Unit: bytes.
  std::uint64_t record_offset = 0;
  /// Offset of the Chunk record holding the message in the file; nullopt outside chunks.
  std::optional<std::uint64_t> chunk_offset;
};

/// The Statistics record of the summary.
struct McapStatistics {
  std::uint64_t message_count = 0;
  std::uint16_t schema_count = 0;
  std::uint32_t channel_count = 0;
  std::uint32_t attachment_count = 0;
  std::uint32_t metadata_count = 0;
  std::uint32_t chunk_count = 0;
  std::uint64_t message_start_time_ns = 0;
  std::uint64_t message_end_time_ns = 0;
  std::map<std::uint16_t, std::uint64_t> channel_message_counts;
};

/// Reads one MCAP file: open, look at its schemas and channels, then pull its messages.
class McapReader {
 public:
  /// Opens `path`: checks the leading magic and the Header, then reads the Footer and summary
  /// (checking summary_crc) or, without them, scans the data section. Error naming the file and
  /// the offset of what is wrong: not an MCAP file, a record that does not fit, a CRC mismatch,
  /// a chunk compressed with an unknown algorithm, a size beyond the options' limits.
  static Result<std::unique_ptr<McapReader>> open(const std::filesystem::path& path,
                                                  const McapReaderOptions& options = {});
  /// The same, of a file's bytes held in memory; `name` stands for the file in errors.
  static Result<std::unique_ptr<McapReader>> open_bytes(std::string bytes, const std::string& name,
                                                        const McapReaderOptions& options = {});
  ~McapReader();
  McapReader(const McapReader&) = delete;
  McapReader& operator=(const McapReader&) = delete;

  const std::string& profile() const { return profile_; }
  const std::string& library() const { return library_; }
  /// True when the summary was used (schemas, channels, statistics and chunk indexes from it).
  bool has_summary() const { return summary_used_; }
  /// Without a summary: why the scan stopped before a Data End record ("" when it reached
  /// one), e.g. "record at offset 1234 needs 5678 bytes, the file ends after 99". The messages
  /// before that point are read; the rest of the file is not.
  const std::string& truncation() const { return truncation_; }

  const std::map<std::uint16_t, McapSchema>& schemas() const { return schemas_; }
  const std::map<std::uint16_t, McapChannel>& channels() const { return channels_; }
  /// The channel on `topic`, if any (the first by id when several share it).
  const McapChannel* channel(std::string_view topic) const;
  /// From the summary; nullopt without one or when it has no Statistics record.
  const std::optional<McapStatistics>& statistics() const { return statistics_; }
  /// Messages the file holds on `channel_id`: the Statistics' count, else counted.
  Result<std::uint64_t> message_count(std::uint16_t channel_id);
  /// Log times of every message on `channel_id`, sorted: from the Message Index records when the
  /// file has them (no chunk decompressed), else read from the chunks. Unit: ns. For a file
  /// whose summary has no Chunk Indexes (messages outside chunks) this and message_count()
  /// read the messages, which rewinds the message cursor: call them before next().
  Result<std::vector<std::uint64_t>> log_times(std::uint16_t channel_id);

  /// Starts reading messages again from the beginning, only those of `channel_ids` (every
  /// channel when empty).
  void rewind(const std::set<std::uint16_t>& channel_ids = {});
  /// The next message in file order (chunks by their offset, records in a chunk in order): for a
  /// recorder that writes as it goes, log-time order per channel. nullopt after the last one.
  /// After an error, every later call returns the same error.
  Result<std::optional<McapMessage>> next();

  /// Size of the file. Unit: bytes.
  std::uint64_t file_size() const { return file_size_; }

 private:
  using ChunkIndex = mcap::ChunkIndex;
  using MessageSink = std::function<void(McapMessage&&)>;
  /// Where a Schema, Channel or Message record is: its offset in the file or, in a chunk, in the
  /// chunk's decompressed records, with the Chunk record's offset in the file.
  struct RecordPlace {
    std::uint64_t offset = 0;
    std::optional<std::uint64_t> chunk_offset;
  };

  /// One record read from the file: its opcode, where it starts and its content.
  struct Record {
    mcap::Opcode opcode{};
    std::uint64_t offset = 0;
    std::string content;
  };

  McapReader(int fd, std::filesystem::path path, std::uint64_t file_size,
             const McapReaderOptions& options);
  static Result<std::unique_ptr<McapReader>> finish_open(std::unique_ptr<McapReader> reader);
  Status error(std::uint64_t offset, const std::string& what) const;
  Status read_at(std::uint64_t offset, std::uint64_t length, std::string& out) const;
  Status read_header();
  /// Ok with `found` false when the file has no complete footer (then it is scanned).
  Status read_footer_and_summary(bool& found);
  Status read_summary(std::uint64_t begin, std::uint64_t end);
  Status check_data_end(std::uint64_t summary_begin);
  Status scan_data_section();
  /// The record starting at `offset` within [offset, end): opcode and content. A record that
  /// does not fit is an error; `limit` caps its content length.
  Status read_record(std::uint64_t offset, std::uint64_t end, std::uint64_t limit,
                     Record& out) const;
  /// A Schema, Channel or Message record of the data section or a chunk: registers schemas and
  /// channels and hands a message to `on_message` (when not null); other kinds are skipped.
  /// Errors name the record's place.
  Status add_record(mcap::Opcode opcode, std::string_view content, RecordPlace place,
                    const MessageSink* on_message);
  /// Verifies and decompresses the Chunk record `chunk`, then walks its records.
  Status walk_chunk_record(const Record& chunk, const MessageSink* on_message);
  /// The same, of the record at `chunk_offset`, which must be a Chunk.
  Status read_chunk(std::uint64_t chunk_offset, const MessageSink* on_message);
  /// Walks the records of a decompressed chunk, each through add_record.
  Status walk_chunk(std::uint64_t chunk_offset, std::string_view records,
                    const MessageSink* on_message);
  Status add_schema(const McapSchema& schema, std::uint64_t offset);
  Status add_channel(const McapChannel& channel, std::uint64_t offset);
  /// The message cursor: with Chunk Indexes it visits chunks through them, else it walks the
  /// data section record by record.
  bool indexed_cursor() const;
  bool cursor_done() const;
  Status load_next_block();
  Status load_chunk_messages(std::uint64_t chunk_offset);
  /// Keeps the messages of the channels asked for in pending_.
  MessageSink keep_wanted();
  Status load_linear_block();

  int fd_ = -1;        // the file; -1 when reading bytes_
  std::string bytes_;  // open_bytes: the whole file
  std::filesystem::path path_;
  std::uint64_t file_size_ = 0;
  McapReaderOptions options_;
  std::string profile_;
  std::string library_;
  bool summary_used_ = false;
  std::string truncation_;
  std::uint64_t data_begin_ = 0;  // first record after the Header
  std::uint64_t data_end_ = 0;    // end of the data section's readable records
  std::map<std::uint16_t, McapSchema> schemas_;
  std::map<std::uint16_t, McapChannel> channels_;
  std::optional<McapStatistics> statistics_;
  std::vector<ChunkIndex> chunk_indexes_;  // sorted by chunk_start_offset
  /// Without a summary: what the opening scan found.
  std::map<std::uint16_t, std::uint64_t> scanned_counts_;
  std::map<std::uint16_t, std::vector<std::uint64_t>> scanned_log_times_;

  // The message cursor.
  std::set<std::uint16_t> wanted_;
  std::size_t next_chunk_ = 0;        // with a summary: the next chunk index to visit
  std::uint64_t next_offset_ = 0;     // without: the next record of the data section
  std::vector<McapMessage> pending_;  // messages of the block being read
  std::size_t pending_next_ = 0;
  Status failed_;
};

}  // namespace needlepick::record
