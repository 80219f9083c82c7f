// A writer of MCAP files (https://mcap.dev/spec), implemented from the published specification
// because no C++ MCAP library is packaged for Debian 12. It writes what Foxglove and the MCAP
// tools need to open a recording at once: messages in uncompressed chunks, a Message Index per
// channel after each chunk, and a summary section (Schemas, Channels, Statistics, Chunk Indexes)
// located by Summary Offset records and the Footer. Every CRC the format defines is filled in.
//
// Not thread-safe: one thread owns a writer. Writing is buffered (std::FILE*); every failed write
// (a full disk included) becomes a Status naming the file, after which the writer is failed and
// returns that same error from every call.
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace needlepick::record {

struct McapWriterOptions {
  /// MCAP Header profile; "" for the JSON messages Foxglove reads (no well-known profile).
  std::string profile = "";
  /// MCAP Header library: free text naming the writer, for debugging a file.
  std::string library = "needlepick";
  /// A chunk is written out (and a new one started) as soon as its records exceed this many
  /// bytes. Larger chunks index more coarsely; smaller ones cost a Chunk Index each.
  std::size_t chunk_size_bytes = 1 << 20;
};

/// What the writer has produced so far.
struct McapStats {
  std::uint64_t messages = 0;  // messages accepted by write_message (written or in the chunk)
  std::uint64_t chunks = 0;    // Chunk records written to the file
  std::uint64_t bytes = 0;     // bytes handed to the file so far; after close, the file size
};

/// Writes one MCAP file: open, register schemas and channels, write messages, close.
class McapWriter {
 public:
  McapWriter() = default;
  /// Closes (finishes the file) if still open; never throws. A failure here cannot be reported:
  /// call close() to learn whether the file is complete.
  ~McapWriter();
  McapWriter(const McapWriter&) = delete;
  McapWriter& operator=(const McapWriter&) = delete;

  /// Creates/truncates `path` and writes the magic and the Header. Error (naming the path and
  /// the errno text) if it cannot be opened or written; error if this writer is already open.
  Status open(const std::filesystem::path& path, const McapWriterOptions& options = {});

  /// Registers a schema (written to the file at once); returns its id (1, 2, ...).
  Result<std::uint16_t> add_schema(std::string_view name, std::string_view encoding,
                                   std::string_view data);

  /// Registers a channel on a schema id returned above (0 = no schema); returns its id
  /// (0, 1, 2, ...). The Channel record is written to the file at once.
  Result<std::uint16_t> add_channel(std::uint16_t schema_id, std::string_view topic,
                                    std::string_view message_encoding,
                                    const std::map<std::string, std::string>& metadata = {});

  /// Appends one message to the current chunk. log_time/publish_time in ns since the epoch; log
  /// times need not be monotonic. Error for an unknown channel (the writer stays usable) or a
  /// failed write (then the writer is failed: every later call returns the same error).
  Status write_message(std::uint16_t channel_id, std::uint32_t sequence, std::uint64_t log_time_ns,
                       std::uint64_t publish_time_ns, std::string_view data);

  /// Writes the last chunk, its message indexes, Data End, the summary section (schemas,
  /// channels, Statistics, Chunk Indexes), the Summary Offset section, the Footer and the closing
  /// magic; flushes and closes. Idempotent: closing a closed (or never opened) writer is OK; a
  /// failed writer closes its file and returns its error again.
  Status close();

  bool is_open() const;
  const McapStats& stats() const;

 private:
  struct SchemaEntry {
    std::uint16_t id;
    std::string record;  // the serialized Schema record, repeated verbatim in the summary
  };
  struct ChannelEntry {
    std::uint16_t id;
    std::string record;  // the serialized Channel record, repeated verbatim in the summary
    std::uint64_t message_count = 0;
  };
  /// One entry of a Message Index: a message's log time and the offset of its record from the
  /// start of the chunk's records.
  struct IndexEntry {
    std::uint64_t log_time_ns;
    std::uint64_t offset_in_chunk_bytes;
  };
  /// Where a written chunk and its message indexes are, for its Chunk Index record.
  struct ChunkLocation {
    std::uint64_t message_start_time_ns;
    std::uint64_t message_end_time_ns;
    std::uint64_t chunk_start_offset_bytes;
    std::uint64_t chunk_length_bytes;
    std::map<std::uint16_t, std::uint64_t> message_index_offsets_bytes;  // by channel id
    std::uint64_t message_index_length_bytes;
    std::uint64_t records_size_bytes;
  };

  Status usable() const;
  Status fail(Status status);
  Status write_error(const char* what, int errno_value);
  Status write_raw(std::string_view bytes);
  Status write_chunk();
  Status write_summary_and_footer();

  std::FILE* file_ = nullptr;
  std::filesystem::path path_;
  McapWriterOptions options_;
  Status failed_;      // the first write error; OK while the writer is healthy
  bool open_ = false;  // open() succeeded and close() has not run
  McapStats stats_;
  std::uint32_t crc_ = 0;  // running CRC-32 of the data section, then of the summary

  std::vector<SchemaEntry> schemas_;
  std::vector<ChannelEntry> channels_;  // indexed by channel id

  // The chunk being built: its records, their log-time bounds and the message indexes.
  std::string chunk_records_;
  std::uint64_t chunk_message_count_ = 0;
  std::uint64_t chunk_start_time_ns_ = 0;
  std::uint64_t chunk_end_time_ns_ = 0;
  std::map<std::uint16_t, std::vector<IndexEntry>> chunk_indexes_;

  std::vector<ChunkLocation> chunks_;
  std::uint64_t message_start_time_ns_ = 0;
  std::uint64_t message_end_time_ns_ = 0;
};

}  // namespace needlepick::record
