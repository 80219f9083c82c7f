// MCAP writer, from the specification at https://mcap.dev/spec (foxglove/mcap,
// website/docs/spec/index.md). Section names below are the specification's.
#include "record/mcap_writer.h"

#include <cerrno>
#include <limits>
#include <system_error>
#include <utility>

#include "record/mcap_format.h"

namespace needlepick::record {

namespace {

using namespace mcap;

// Chunk record content around its records, uncompressed (compression ""): message_start_time,
// message_end_time, uncompressed_size, uncompressed_crc, compression (4 + 0), records length.
constexpr std::uint64_t kChunkFixedBytes = 8 + 8 + 8 + 4 + 4 + 8;
// One Message Index entry (Tuple<Timestamp, uint64>), one Map<uint16, uint64> entry.
constexpr std::uint64_t kIndexEntryBytes = 8 + 8;
constexpr std::uint64_t kMapU16U64EntryBytes = 2 + 8;

constexpr std::uint64_t kMaxU32 = std::numeric_limits<std::uint32_t>::max();

// "Serialization": little-endian fixed-width integers, whatever the host's byte order.
template <typename T>
void put_le(std::string& out, T value) {
  for (std::size_t i = 0; i < sizeof(T); ++i) {
    out.push_back(static_cast<char>((value >> (8 * i)) & 0xFFU));
  }
}

void put_opcode(std::string& out, Opcode opcode) {
  out.push_back(static_cast<char>(static_cast<std::uint8_t>(opcode)));
}

// String and the uint32 length-prefixed Bytes: the caller has checked that the size fits.
void put_string(std::string& out, std::string_view text) {
  put_le(out, static_cast<std::uint32_t>(text.size()));
  out.append(text);
}

void put_map_u16_u64(std::string& out, const std::map<std::uint16_t, std::uint64_t>& map) {
  put_le(out, static_cast<std::uint32_t>(map.size() * kMapU16U64EntryBytes));
  for (const auto& [key, value] : map) {
    put_le(out, key);
    put_le(out, value);
  }
}

std::string make_record(Opcode opcode, std::string_view content) {
  std::string record;
  record.reserve(kRecordPrefixBytes + content.size());
  put_opcode(record, opcode);
  put_le(record, static_cast<std::uint64_t>(content.size()));
  record.append(content);
  return record;
}

Status too_long(std::string_view what, std::size_t size_bytes) {
  return Status(StatusCode::kInvalidArgument, "mcap: " + std::string(what) + " of " +
                                                  std::to_string(size_bytes) +
                                                  " bytes exceeds the format's 4 GiB limit");
}

void update_bounds(std::uint64_t count_before, std::uint64_t log_time_ns, std::uint64_t& start_ns,
                   std::uint64_t& end_ns) {
  // Log times need not be monotonic (several sources, late stamps): keep the true min and max.
  if (count_before == 0 || log_time_ns < start_ns) start_ns = log_time_ns;
  if (count_before == 0 || log_time_ns > end_ns) end_ns = log_time_ns;
}

}  // namespace

McapWriter::~McapWriter() {
  // A destructor has no one to report to; close() is where the caller learns about errors.
  try {
    (void)close();
  } catch (...) {  // NOLINT(bugprone-empty-catch): must not throw, see above
  }
}

bool McapWriter::is_open() const { return open_; }

const McapStats& McapWriter::stats() const { return stats_; }

Status McapWriter::open(const std::filesystem::path& path, const McapWriterOptions& options) {
  if (open_) {
    return Status(StatusCode::kFailedPrecondition,
                  "mcap: writer is already open on '" + path_.string() + "'");
  }
  if (options.profile.size() > kMaxU32) return too_long("header profile", options.profile.size());
  if (options.library.size() > kMaxU32) return too_long("header library", options.library.size());

  // A writer is reusable after close(): start from a clean slate.
  path_ = path;
  options_ = options;
  failed_ = Status::ok();
  stats_ = {};
  crc_ = 0;
  schemas_.clear();
  channels_.clear();
  chunk_records_.clear();
  chunk_message_count_ = 0;
  chunk_start_time_ns_ = 0;
  chunk_end_time_ns_ = 0;
  chunk_indexes_.clear();
  chunks_.clear();
  message_start_time_ns_ = 0;
  message_end_time_ns_ = 0;

  file_ = std::fopen(path.c_str(), "wb");
  if (file_ == nullptr) {
    const int open_errno = errno;  // before anything else can change it
    return Status(StatusCode::kUnavailable, "mcap: cannot open '" + path.string() + "': " +
                                                std::generic_category().message(open_errno));
  }
  open_ = true;

  std::string header;
  put_string(header, options_.profile);
  put_string(header, options_.library);
  Status status = write_raw(kMagic);
  if (status) status = write_raw(make_record(Opcode::kHeader, header));
  // Flushed at once so that a device that is full or read-only fails here, not at the end of a
  // recording.
  if (status && std::fflush(file_) != 0) status = fail(write_error("write to", errno));
  if (!status) {
    std::fclose(file_);  // the error being reported is the first one
    file_ = nullptr;
    open_ = false;
    failed_ = Status::ok();  // not open: later calls say so, and open() may be retried
    return status;
  }
  return Status::ok();
}

Result<std::uint16_t> McapWriter::add_schema(std::string_view name, std::string_view encoding,
                                             std::string_view data) {
  if (Status status = usable(); !status) return status;
  // Schema ids are uint16 and 0 means "no schema".
  if (schemas_.size() >= std::numeric_limits<std::uint16_t>::max()) {
    return Status(StatusCode::kInvalidArgument,
                  "mcap: too many schemas (65535) in '" + path_.string() + "'");
  }
  if (name.size() > kMaxU32) return too_long("schema name", name.size());
  if (encoding.size() > kMaxU32) return too_long("schema encoding", encoding.size());
  if (data.size() > kMaxU32) return too_long("schema data", data.size());

  const auto id = static_cast<std::uint16_t>(schemas_.size() + 1);
  std::string content;
  put_le(content, id);
  put_string(content, name);
  put_string(content, encoding);
  put_string(content, data);
  std::string record = make_record(Opcode::kSchema, content);
  // Into the data section at once, outside any chunk, so that it precedes every message of a
  // channel on it whichever chunk that message lands in.
  if (Status status = write_raw(record); !status) return status;
  schemas_.push_back({id, std::move(record)});
  return id;
}

Result<std::uint16_t> McapWriter::add_channel(std::uint16_t schema_id, std::string_view topic,
                                              std::string_view message_encoding,
                                              const std::map<std::string, std::string>& metadata) {
  if (Status status = usable(); !status) return status;
  if (schema_id > schemas_.size()) {
    return Status(StatusCode::kInvalidArgument,
                  "mcap: unknown schema id " + std::to_string(schema_id) + " for channel '" +
                      std::string(topic) + "' in '" + path_.string() + "'");
  }
  if (channels_.size() > std::numeric_limits<std::uint16_t>::max()) {
    return Status(StatusCode::kInvalidArgument,
                  "mcap: too many channels (65536) in '" + path_.string() + "'");
  }
  if (topic.size() > kMaxU32) return too_long("channel topic", topic.size());
  if (message_encoding.size() > kMaxU32) {
    return too_long("channel message encoding", message_encoding.size());
  }
  std::uint64_t metadata_bytes = 0;
  for (const auto& [key, value] : metadata) metadata_bytes += 4 + key.size() + 4 + value.size();
  if (metadata_bytes > kMaxU32) return too_long("channel metadata", metadata_bytes);

  const auto id = static_cast<std::uint16_t>(channels_.size());
  std::string content;
  put_le(content, id);
  put_le(content, schema_id);
  put_string(content, topic);
  put_string(content, message_encoding);
  put_le(content, static_cast<std::uint32_t>(metadata_bytes));
  for (const auto& [key, value] : metadata) {
    put_string(content, key);
    put_string(content, value);
  }
  std::string record = make_record(Opcode::kChannel, content);
  if (Status status = write_raw(record); !status) return status;
  channels_.push_back({id, std::move(record)});
  return id;
}

Status McapWriter::write_message(std::uint16_t channel_id, std::uint32_t sequence,
                                 std::uint64_t log_time_ns, std::uint64_t publish_time_ns,
                                 std::string_view data) {
  if (Status status = usable(); !status) return status;
  if (channel_id >= channels_.size()) {
    // The caller's mistake, not the file's: the writer stays usable.
    return Status(StatusCode::kInvalidArgument, "mcap: unknown channel id " +
                                                    std::to_string(channel_id) + " (" +
                                                    std::to_string(channels_.size()) +
                                                    " registered) in '" + path_.string() + "'");
  }

  // The Message Index entry points at the record's opcode, from the start of the chunk's
  // (uncompressed) records.
  chunk_indexes_[channel_id].push_back({log_time_ns, chunk_records_.size()});
  put_opcode(chunk_records_, Opcode::kMessage);
  put_le(chunk_records_, kMessageFixedBytes + data.size());
  put_le(chunk_records_, channel_id);
  put_le(chunk_records_, sequence);
  put_le(chunk_records_, log_time_ns);
  put_le(chunk_records_, publish_time_ns);
  chunk_records_.append(data);

  update_bounds(chunk_message_count_, log_time_ns, chunk_start_time_ns_, chunk_end_time_ns_);
  update_bounds(stats_.messages, log_time_ns, message_start_time_ns_, message_end_time_ns_);
  ++chunk_message_count_;
  ++stats_.messages;
  ++channels_[channel_id].message_count;

  if (chunk_records_.size() > options_.chunk_size_bytes) return write_chunk();
  return Status::ok();
}

Status McapWriter::close() {
  if (!open_) return failed_;  // OK when never opened or already closed cleanly
  Status status = failed_;
  if (status) status = write_chunk();
  if (status) status = write_summary_and_footer();
  if (status && std::fflush(file_) != 0) status = fail(write_error("write to", errno));
  const int close_result = std::fclose(file_);
  const int close_errno = errno;
  file_ = nullptr;
  open_ = false;
  // fclose flushes nothing more here, but reports a deferred error (e.g. NFS quota) on close.
  if (status && close_result != 0) status = fail(write_error("close", close_errno));
  return status;
}

Status McapWriter::usable() const {
  if (!failed_.is_ok()) return failed_;
  if (!open_) {
    return Status(StatusCode::kFailedPrecondition,
                  path_.empty() ? std::string("mcap: writer is not open")
                                : "mcap: writer for '" + path_.string() + "' is not open");
  }
  return Status::ok();
}

Status McapWriter::fail(Status status) {
  if (failed_.is_ok()) failed_ = std::move(status);
  return failed_;
}

Status McapWriter::write_error(const char* what, int errno_value) {
  return Status(StatusCode::kUnavailable,
                std::string("mcap: ") + what + " '" + path_.string() +
                    "' failed: " + std::generic_category().message(errno_value));
}

Status McapWriter::write_raw(std::string_view bytes) {
  if (bytes.empty()) return Status::ok();
  if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size()) {
    return fail(write_error("write to", errno));
  }
  crc_ = crc32_update(crc_, bytes);
  stats_.bytes += bytes.size();
  return Status::ok();
}

Status McapWriter::write_chunk() {
  if (chunk_message_count_ == 0) return Status::ok();
  // "Message Index": records is an Array, whose byte length is a uint32.
  for (const auto& [channel_id, entries] : chunk_indexes_) {
    if (entries.size() * kIndexEntryBytes > kMaxU32) {
      return fail(Status(StatusCode::kInvalidArgument,
                         "mcap: a chunk of '" + path_.string() + "' holds " +
                             std::to_string(entries.size()) + " messages of channel " +
                             std::to_string(channel_id) +
                             ", more than a Message Index can list: lower chunk_size_bytes"));
    }
  }

  ChunkLocation location{};
  location.message_start_time_ns = chunk_start_time_ns_;
  location.message_end_time_ns = chunk_end_time_ns_;
  location.chunk_start_offset_bytes = stats_.bytes;
  location.records_size_bytes = chunk_records_.size();

  std::string prefix;
  put_opcode(prefix, Opcode::kChunk);
  put_le(prefix, kChunkFixedBytes + location.records_size_bytes);
  put_le(prefix, chunk_start_time_ns_);
  put_le(prefix, chunk_end_time_ns_);
  put_le(prefix, location.records_size_bytes);      // uncompressed_size
  put_le(prefix, crc32_update(0, chunk_records_));  // uncompressed_crc
  put_string(prefix, "");                           // compression: none
  put_le(prefix, location.records_size_bytes);      // records length
  // The records are written from the chunk buffer itself rather than copied behind the prefix.
  if (Status status = write_raw(prefix); !status) return status;
  if (Status status = write_raw(chunk_records_); !status) return status;
  location.chunk_length_bytes = prefix.size() + location.records_size_bytes;

  // "A sequence of Message Index records occurs immediately after each chunk", one per channel
  // with a message in it.
  const std::uint64_t message_index_start_bytes = stats_.bytes;
  std::string content;
  for (const auto& [channel_id, entries] : chunk_indexes_) {
    content.clear();
    put_le(content, channel_id);
    put_le(content, static_cast<std::uint32_t>(entries.size() * kIndexEntryBytes));
    for (const IndexEntry& entry : entries) {
      put_le(content, entry.log_time_ns);
      put_le(content, entry.offset_in_chunk_bytes);
    }
    location.message_index_offsets_bytes[channel_id] = stats_.bytes;
    if (Status status = write_raw(make_record(Opcode::kMessageIndex, content)); !status) {
      return status;
    }
  }
  location.message_index_length_bytes = stats_.bytes - message_index_start_bytes;
  chunks_.push_back(std::move(location));
  ++stats_.chunks;

  // clear() keeps the buffer's capacity: the next chunk reuses it without reallocating.
  chunk_records_.clear();
  chunk_indexes_.clear();
  chunk_message_count_ = 0;
  chunk_start_time_ns_ = 0;
  chunk_end_time_ns_ = 0;
  return Status::ok();
}

Status McapWriter::write_summary_and_footer() {
  // "Data End": data_section_crc is the CRC-32 of all bytes from the beginning of the file up to
  // the Data End record (the current spec's wording; leading magic and Header included).
  std::string data_end;
  put_le(data_end, crc_);
  if (Status status = write_raw(make_record(Opcode::kDataEnd, data_end)); !status) return status;

  // "Summary Section": records grouped by opcode; each group is located by a Summary Offset.
  // Channels precede Statistics, as required when channel_message_counts is not empty.
  const std::uint64_t summary_start_bytes = stats_.bytes;
  crc_ = 0;  // from here on: the summary CRC
  struct Group {
    Opcode opcode;
    std::uint64_t start_bytes;
    std::uint64_t length_bytes;
  };
  std::vector<Group> groups;
  auto write_group = [&](Opcode opcode, std::string_view records) -> Status {
    if (records.empty()) return Status::ok();
    groups.push_back({opcode, stats_.bytes, records.size()});
    return write_raw(records);
  };

  std::string records;
  for (const SchemaEntry& schema : schemas_) records += schema.record;
  if (Status status = write_group(Opcode::kSchema, records); !status) return status;

  records.clear();
  for (const ChannelEntry& channel : channels_) records += channel.record;
  if (Status status = write_group(Opcode::kChannel, records); !status) return status;

  std::string content;
  put_le(content, stats_.messages);
  put_le(content, static_cast<std::uint16_t>(schemas_.size()));
  put_le(content, static_cast<std::uint32_t>(channels_.size()));
  put_le(content, std::uint32_t{0});  // attachment_count: this writer writes none
  put_le(content, std::uint32_t{0});  // metadata_count: this writer writes none
  put_le(content, static_cast<std::uint32_t>(stats_.chunks));
  put_le(content, message_start_time_ns_);
  put_le(content, message_end_time_ns_);
  // Every channel, those without messages too (count 0): a reader lists what was recorded.
  put_le(content, static_cast<std::uint32_t>(channels_.size() * kMapU16U64EntryBytes));
  for (const ChannelEntry& channel : channels_) {
    put_le(content, channel.id);
    put_le(content, channel.message_count);
  }
  if (Status status = write_group(Opcode::kStatistics, make_record(Opcode::kStatistics, content));
      !status) {
    return status;
  }

  records.clear();
  for (const ChunkLocation& chunk : chunks_) {
    content.clear();
    put_le(content, chunk.message_start_time_ns);
    put_le(content, chunk.message_end_time_ns);
    put_le(content, chunk.chunk_start_offset_bytes);
    put_le(content, chunk.chunk_length_bytes);
    put_map_u16_u64(content, chunk.message_index_offsets_bytes);
    put_le(content, chunk.message_index_length_bytes);
    put_string(content, "");                    // compression: none
    put_le(content, chunk.records_size_bytes);  // compressed_size
    put_le(content, chunk.records_size_bytes);  // uncompressed_size
    records += make_record(Opcode::kChunkIndex, content);
  }
  if (Status status = write_group(Opcode::kChunkIndex, records); !status) return status;

  // "Summary Offset Section".
  const std::uint64_t summary_offset_start_bytes = stats_.bytes;
  records.clear();
  for (const Group& group : groups) {
    content.clear();
    put_opcode(content, group.opcode);
    put_le(content, group.start_bytes);
    put_le(content, group.length_bytes);
    records += make_record(Opcode::kSummaryOffset, content);
  }
  if (Status status = write_raw(records); !status) return status;

  // "Footer": summary_crc covers the summary and summary offset sections and the Footer up to
  // and including summary_offset_start.
  std::string footer;
  put_opcode(footer, Opcode::kFooter);
  put_le(footer, kFooterContentBytes);
  put_le(footer, summary_start_bytes);
  put_le(footer, summary_offset_start_bytes);
  if (Status status = write_raw(footer); !status) return status;
  footer.clear();
  put_le(footer, crc_);
  footer.append(kMagic);
  return write_raw(footer);
}

}  // namespace needlepick::record
