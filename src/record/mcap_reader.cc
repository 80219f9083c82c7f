// MCAP reader, from the specification at https://mcap.dev/spec (foxglove/mcap,
// website/docs/spec/index.md; compression formats from registry.md). Section and field names
// below are the specification's.
#include "record/mcap_reader.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <system_error>
#include <utility>

#include "record/mcap_format.h"
#include "record/mcap_records.h"

namespace needlepick::record {

namespace {

using namespace mcap;

// The whole Footer record.
constexpr std::uint64_t kFooterRecordBytes = kRecordPrefixBytes + kFooterContentBytes;
// summary_crc covers the Footer up to and including summary_offset_start.
constexpr std::uint64_t kFooterCrcBytes = kRecordPrefixBytes + 8 + 8;
// Data End: data_section_crc (4).
constexpr std::uint64_t kDataEndRecordBytes = kRecordPrefixBytes + 4;
// The data section CRC is computed over blocks of this size when the summary is used.
constexpr std::uint64_t kCrcBlockBytes = 1 << 20;

}  // namespace

Result<std::unique_ptr<McapReader>> McapReader::open(const std::filesystem::path& path,
                                                     const McapReaderOptions& options) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int open_errno = errno;
    return Status(StatusCode::kUnavailable, "mcap: cannot open '" + path.string() + "': " +
                                                std::generic_category().message(open_errno));
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    return Status(StatusCode::kInvalidArgument,
                  "mcap: '" + path.string() + "' is not a regular file");
  }
  return finish_open(std::unique_ptr<McapReader>(
      new McapReader(fd, path, static_cast<std::uint64_t>(st.st_size), options)));
}

Result<std::unique_ptr<McapReader>> McapReader::open_bytes(std::string bytes,
                                                           const std::string& name,
                                                           const McapReaderOptions& options) {
  const auto size = static_cast<std::uint64_t>(bytes.size());
  std::unique_ptr<McapReader> reader(new McapReader(-1, name, size, options));
  reader->bytes_ = std::move(bytes);
  return finish_open(std::move(reader));
}

Result<std::unique_ptr<McapReader>> McapReader::finish_open(std::unique_ptr<McapReader> reader) {
  if (Status s = reader->read_header(); !s) return s;
  bool found = false;
  if (!reader->options_.ignore_summary) {
    if (Status s = reader->read_footer_and_summary(found); !s) return s;
  }
  if (!found) {
    if (Status s = reader->scan_data_section(); !s) return s;
  }
  reader->rewind();
  return reader;
}

McapReader::McapReader(int fd, std::filesystem::path path, std::uint64_t file_size,
                       const McapReaderOptions& options)
    : fd_(fd), path_(std::move(path)), file_size_(file_size), options_(options) {}

McapReader::~McapReader() {
  if (fd_ >= 0) ::close(fd_);
}

Status McapReader::error(std::uint64_t offset, const std::string& what) const {
  return Status(StatusCode::kInvalidArgument, "mcap: '" + path_.string() + "': " + what +
                                                  " (at offset " + std::to_string(offset) + ")");
}

Status McapReader::read_at(std::uint64_t offset, std::uint64_t length, std::string& out) const {
  // Callers have checked that [offset, offset + length) lies in the file, so that `length` is
  // bounded by its size before anything is allocated.
  if (offset > file_size_ || length > file_size_ - offset) {
    return error(offset, std::to_string(length) + " bytes needed, the file ends after " +
                             std::to_string(file_size_));
  }
  if (fd_ < 0) {
    out.assign(bytes_, static_cast<std::size_t>(offset), static_cast<std::size_t>(length));
    return Status::ok();
  }
  out.resize(static_cast<std::size_t>(length));
  std::uint64_t done = 0;
  while (done < length) {
    const ssize_t n = ::pread(fd_, out.data() + done, static_cast<std::size_t>(length - done),
                              static_cast<off_t>(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int read_errno = errno;
      return Status(StatusCode::kUnavailable,
                    "mcap: cannot read '" + path_.string() + "' at offset " +
                        std::to_string(offset + done) + ": " +
                        (n == 0 ? std::string("unexpected end of file")
                                : std::generic_category().message(read_errno)));
    }
    done += static_cast<std::uint64_t>(n);
  }
  return Status::ok();
}

Status McapReader::read_record(std::uint64_t offset, std::uint64_t end, std::uint64_t limit,
                               Record& out) const {
  if (offset > end || end - offset < kRecordPrefixBytes) {
    return error(offset, "a record needs 9 bytes (opcode and length), " +
                             std::to_string(end > offset ? end - offset : 0) + " are left");
  }
  std::string prefix;
  if (Status s = read_at(offset, kRecordPrefixBytes, prefix); !s) return s;
  out.opcode = static_cast<Opcode>(prefix[0]);
  out.offset = offset;
  const std::uint64_t length = get_le<std::uint64_t>(prefix.data() + 1);
  if (out.opcode == Opcode{0}) return error(offset, "opcode 0x00 is not a valid record opcode");
  if (length > end - offset - kRecordPrefixBytes) {
    return error(offset, opcode_text(out.opcode) + " record claims " + std::to_string(length) +
                             " bytes, only " + std::to_string(end - offset - kRecordPrefixBytes) +
                             " are left");
  }
  if (length > limit) {
    return error(offset, opcode_text(out.opcode) + " record of " + std::to_string(length) +
                             " bytes exceeds the reader's limit of " + std::to_string(limit));
  }
  return read_at(offset + kRecordPrefixBytes, length, out.content);
}

Status McapReader::read_header() {
  std::string magic;
  if (file_size_ < kMagic.size()) {
    return error(0, "file of " + std::to_string(file_size_) +
                        " bytes is too short for the MCAP magic: not an MCAP file");
  }
  if (Status s = read_at(0, kMagic.size(), magic); !s) return s;
  if (magic.compare(0, 5, kMagic.substr(0, 5)) != 0) {
    return error(0, "no MCAP magic at the start: not an MCAP file");
  }
  if (magic != kMagic) {
    return error(5, "MCAP major version '" + std::string(1, magic[5]) +
                        "' is not the version this reader knows ('0')");
  }
  Record header;
  if (Status s = read_record(kMagic.size(), file_size_, options_.max_record_bytes, header); !s) {
    return s;
  }
  if (header.opcode != Opcode::kHeader) {
    return error(kMagic.size(),
                 "the first record is " + opcode_text(header.opcode) + ", not a Header");
  }
  FieldReader f(header.content, Opcode::kHeader);
  profile_ = f.string("profile");
  library_ = f.string("library");
  if (!f.ok()) return error(kMagic.size(), f.problem());
  data_begin_ = kMagic.size() + kRecordPrefixBytes + header.content.size();
  return Status::ok();
}

Status McapReader::read_footer_and_summary(bool& found) {
  found = false;
  // Magic, Header, Footer, magic: nothing shorter has a footer (it is then scanned).
  if (file_size_ < data_begin_ + kFooterRecordBytes + kMagic.size()) return Status::ok();
  std::string tail;
  const std::uint64_t footer_offset = file_size_ - kMagic.size() - kFooterRecordBytes;
  if (Status s = read_at(footer_offset, kFooterRecordBytes + kMagic.size(), tail); !s) return s;
  // Without the trailing magic the file did not finish: no summary to trust.
  if (std::string_view(tail).substr(kFooterRecordBytes) != kMagic) return Status::ok();
  if (static_cast<Opcode>(tail[0]) != Opcode::kFooter ||
      get_le<std::uint64_t>(tail.data() + 1) != kFooterContentBytes) {
    return error(footer_offset, "the trailing magic is not preceded by a 20-byte Footer record");
  }
  const std::uint64_t summary_start = get_le<std::uint64_t>(tail.data() + 9);
  const std::uint64_t summary_offset_start = get_le<std::uint64_t>(tail.data() + 17);
  const std::uint32_t summary_crc = get_le<std::uint32_t>(tail.data() + 25);
  if (summary_start != 0 && (summary_start < data_begin_ || summary_start > footer_offset)) {
    return error(footer_offset, "Footer summary_start " + std::to_string(summary_start) +
                                    " is outside the file's sections");
  }
  if (summary_offset_start != 0 && (summary_offset_start < std::max(summary_start, data_begin_) ||
                                    summary_offset_start > footer_offset)) {
    return error(footer_offset, "Footer summary_offset_start " +
                                    std::to_string(summary_offset_start) +
                                    " is outside the file's sections");
  }
  const std::uint64_t summary_end =
      summary_offset_start != 0 ? summary_offset_start : footer_offset;
  // Where the summary (or, without one, the summary offsets or the Footer) begins: the data
  // section ends there.
  const std::uint64_t summary_begin = summary_start != 0 ? summary_start : summary_end;
  if (summary_crc != 0) {
    const std::uint64_t length = footer_offset + kFooterCrcBytes - summary_begin;
    if (length > options_.max_record_bytes) {
      return error(summary_begin, "summary of " + std::to_string(length) +
                                      " bytes exceeds the reader's limit of " +
                                      std::to_string(options_.max_record_bytes));
    }
    std::string bytes;
    if (Status s = read_at(summary_begin, length, bytes); !s) return s;
    const std::uint32_t crc = crc32_update(0, bytes);
    if (crc != summary_crc) {
      return error(summary_begin, "summary CRC mismatch: the Footer says " +
                                      std::to_string(summary_crc) + ", the bytes give " +
                                      std::to_string(crc));
    }
  }
  if (Status s = check_data_end(summary_begin); !s) return s;
  if (summary_start == 0) return Status::ok();  // a footer but no summary: scanned
  if (Status s = read_summary(summary_start, summary_end); !s) return s;
  found = true;
  summary_used_ = true;
  return Status::ok();
}

Status McapReader::check_data_end(std::uint64_t summary_begin) {
  data_end_ = summary_begin;
  if (summary_begin < data_begin_ + kDataEndRecordBytes) return Status::ok();
  const std::uint64_t offset = summary_begin - kDataEndRecordBytes;
  std::string record;
  if (Status s = read_at(offset, kDataEndRecordBytes, record); !s) return s;
  // "The last record in the data section MUST be the Data End record"; files of writers that
  // leave it out are read without the data section CRC.
  if (static_cast<Opcode>(record[0]) != Opcode::kDataEnd ||
      get_le<std::uint64_t>(record.data() + 1) != 4) {
    return Status::ok();
  }
  data_end_ = offset;
  const std::uint32_t expected = get_le<std::uint32_t>(record.data() + kRecordPrefixBytes);
  if (expected == 0 || !options_.check_data_crc) return Status::ok();
  std::uint32_t crc = 0;
  std::string block;
  for (std::uint64_t at = 0; at < offset; at += kCrcBlockBytes) {
    if (Status s = read_at(at, std::min(kCrcBlockBytes, offset - at), block); !s) return s;
    crc = crc32_update(crc, block);
  }
  if (crc != expected) {
    return error(offset, "data section CRC mismatch: Data End says " + std::to_string(expected) +
                             ", the bytes give " + std::to_string(crc));
  }
  return Status::ok();
}

Status McapReader::read_summary(std::uint64_t begin, std::uint64_t end) {
  if (end - begin > options_.max_record_bytes) {
    return error(begin, "summary of " + std::to_string(end - begin) +
                            " bytes exceeds the reader's limit of " +
                            std::to_string(options_.max_record_bytes));
  }
  for (std::uint64_t at = begin; at < end;) {
    Record r;
    if (Status s = read_record(at, end, options_.max_record_bytes, r); !s) return s;
    switch (r.opcode) {
      case Opcode::kSchema:
      case Opcode::kChannel:
        if (Status s = add_record(r.opcode, r.content, {at, std::nullopt}, nullptr); !s) return s;
        break;
      case Opcode::kStatistics: {
        Result<McapStatistics> statistics = parse_statistics(r.content);
        if (!statistics) return error(at, statistics.status().message());
        statistics_ = std::move(statistics).value();
        break;
      }
      case Opcode::kChunkIndex: {
        Result<ChunkIndex> index = parse_chunk_index(r.content);
        if (!index) return error(at, index.status().message());
        ChunkIndex c = std::move(index).value();
        if (c.chunk_start_offset < data_begin_ || c.chunk_start_offset > data_end_ ||
            c.chunk_length > data_end_ - c.chunk_start_offset ||
            c.chunk_length < kRecordPrefixBytes) {
          return error(at, "Chunk Index points at a chunk of " + std::to_string(c.chunk_length) +
                               " bytes at offset " + std::to_string(c.chunk_start_offset) +
                               ", outside the data section [" + std::to_string(data_begin_) + ", " +
                               std::to_string(data_end_) + ")");
        }
        for (const auto& [channel_id, offset] : c.message_index_offsets) {
          if (offset < data_begin_ || offset >= data_end_) {
            return error(at, "Chunk Index puts the Message Index of channel " +
                                 std::to_string(channel_id) + " at offset " +
                                 std::to_string(offset) + ", outside the data section");
          }
        }
        chunk_indexes_.push_back(std::move(c));
        break;
      }
      default:
        break;  // Attachment and Metadata Indexes, records of later versions
    }
    at += kRecordPrefixBytes + r.content.size();
  }
  std::sort(chunk_indexes_.begin(), chunk_indexes_.end(),
            [](const ChunkIndex& a, const ChunkIndex& b) {
              return a.chunk_start_offset < b.chunk_start_offset;
            });
  for (const ChunkIndex& c : chunk_indexes_) {
    for (const auto& [channel_id, offset] : c.message_index_offsets) {
      if (!channels_.count(channel_id)) {
        return error(c.chunk_start_offset, "the Chunk Index of this chunk names channel " +
                                               std::to_string(channel_id) +
                                               ", which the summary has no Channel record for");
      }
    }
  }
  return Status::ok();
}

Status McapReader::add_schema(const McapSchema& schema, std::uint64_t offset) {
  // "A Schema record with an id of zero is invalid and should be ignored by readers."
  if (schema.id == 0) return Status::ok();
  const auto [it, inserted] = schemas_.emplace(schema.id, schema);
  if (!inserted && !same(it->second, schema)) {
    return error(offset, "Schema " + std::to_string(schema.id) +
                             " differs from an earlier Schema record with that id");
  }
  return Status::ok();
}

Status McapReader::add_channel(const McapChannel& channel, std::uint64_t offset) {
  if (channel.schema_id != 0 && !schemas_.count(channel.schema_id)) {
    return error(offset, "Channel " + std::to_string(channel.id) + " ('" + channel.topic +
                             "') refers to schema " + std::to_string(channel.schema_id) +
                             ", which no earlier Schema record defines");
  }
  const auto [it, inserted] = channels_.emplace(channel.id, channel);
  if (!inserted && !same(it->second, channel)) {
    return error(offset, "Channel " + std::to_string(channel.id) + " ('" + channel.topic +
                             "') differs from an earlier Channel record with that id");
  }
  return Status::ok();
}

Status McapReader::add_record(Opcode opcode, std::string_view content, RecordPlace place,
                              const MessageSink* on_message) {
  const auto fail = [&](const std::string& what) {
    if (!place.chunk_offset) return error(place.offset, what);
    return error(*place.chunk_offset,
                 what + ", at offset " + std::to_string(place.offset) + " of the chunk's records");
  };
  // Schemas and Channels are named by where they are in the file: a chunk by its offset.
  const std::uint64_t file_offset = place.chunk_offset.value_or(place.offset);
  if (opcode == Opcode::kSchema) {
    Result<McapSchema> schema = parse_schema(content);
    if (!schema) return fail(schema.status().message());
    return add_schema(*schema, file_offset);
  }
  if (opcode == Opcode::kChannel) {
    Result<McapChannel> channel = parse_channel(content);
    if (!channel) return fail(channel.status().message());
    return add_channel(*channel, file_offset);
  }
  if (opcode == Opcode::kMessage) {
    Result<McapMessage> message = parse_message(content);
    if (!message) return fail(message.status().message());
    if (!channels_.count(message->channel_id)) {
      return fail("Message on channel " + std::to_string(message->channel_id) +
                  ", which no earlier Channel record defines");
    }
    if (on_message != nullptr) {
      McapMessage m = std::move(message).value();
      m.record_offset = place.offset;
      m.chunk_offset = place.chunk_offset;
      (*on_message)(std::move(m));
    }
  }
  return Status::ok();
}

Status McapReader::walk_chunk_record(const Record& chunk, const MessageSink* on_message) {
  std::string records;
  if (std::string problem = decompress_chunk(chunk.content, options_.max_chunk_bytes, records);
      !problem.empty()) {
    return error(chunk.offset, problem);
  }
  return walk_chunk(chunk.offset, records, on_message);
}

Status McapReader::read_chunk(std::uint64_t chunk_offset, const MessageSink* on_message) {
  Record r;
  if (Status s = read_record(chunk_offset, data_end_, options_.max_chunk_bytes, r); !s) {
    return s;
  }
  if (r.opcode != Opcode::kChunk) {
    return error(chunk_offset,
                 "a Chunk Index points at a " + opcode_text(r.opcode) + " record, not a Chunk");
  }
  return walk_chunk_record(r, on_message);
}

Status McapReader::walk_chunk(std::uint64_t chunk_offset, std::string_view records,
                              const MessageSink* on_message) {
  const auto fail = [&](std::uint64_t at, const std::string& what) {
    return error(chunk_offset,
                 what + ", at offset " + std::to_string(at) + " of the chunk's records");
  };
  for (std::uint64_t at = 0; at < records.size();) {
    if (records.size() - at < kRecordPrefixBytes) {
      return fail(at, "the chunk's records end inside a record's opcode and length");
    }
    const auto opcode = static_cast<Opcode>(records[at]);
    const std::uint64_t length = get_le<std::uint64_t>(records.data() + at + 1);
    if (opcode == Opcode{0}) return fail(at, "opcode 0x00 is not a valid record opcode");
    if (length > records.size() - at - kRecordPrefixBytes) {
      return fail(at, opcode_text(opcode) + " record claims " + std::to_string(length) +
                          " bytes, the chunk's records hold " +
                          std::to_string(records.size() - at - kRecordPrefixBytes) + " more");
    }
    const std::string_view content =
        records.substr(at + kRecordPrefixBytes, static_cast<std::size_t>(length));
    if (Status s = add_record(opcode, content, {at, chunk_offset}, on_message); !s) return s;
    // Other records in a chunk (none is allowed today but Schema, Channel and Message) are
    // skipped, as records of a later version.
    at += kRecordPrefixBytes + length;
  }
  return Status::ok();
}

Status McapReader::scan_data_section() {
  // Without a summary, everything the reader reports comes from one pass over the data section,
  // which stops at Data End, at the Footer of a file without Data End, or at the first record
  // that the file does not hold in full (a recording that stopped while writing it).
  const std::uint64_t end = data_end_ != 0 ? data_end_ : file_size_;
  schemas_.clear();
  channels_.clear();
  statistics_.reset();
  chunk_indexes_.clear();
  summary_used_ = false;
  std::uint32_t crc = 0;
  {
    std::string head;
    if (Status s = read_at(0, data_begin_, head); !s) return s;
    crc = crc32_update(crc, head);
  }
  const MessageSink count = [this](McapMessage&& m) {
    ++scanned_counts_[m.channel_id];
    scanned_log_times_[m.channel_id].push_back(m.log_time_ns);
  };
  std::uint64_t at = data_begin_;
  data_end_ = end;
  while (at < end) {
    if (end - at < kRecordPrefixBytes) {
      truncation_ = "the file ends " + std::to_string(end - at) +
                    " bytes into the record at offset " + std::to_string(at);
      data_end_ = at;
      break;
    }
    std::string prefix;
    if (Status s = read_at(at, kRecordPrefixBytes, prefix); !s) return s;
    const auto opcode = static_cast<Opcode>(prefix[0]);
    const std::uint64_t length = get_le<std::uint64_t>(prefix.data() + 1);
    if (opcode == Opcode{0}) return error(at, "opcode 0x00 is not a valid record opcode");
    if (length > end - at - kRecordPrefixBytes) {
      truncation_ = opcode_text(opcode) + " record at offset " + std::to_string(at) + " needs " +
                    std::to_string(length) + " bytes, the file ends after " +
                    std::to_string(end - at - kRecordPrefixBytes);
      data_end_ = at;
      break;
    }
    if (opcode == Opcode::kFooter) {  // a file with a Footer but without Data End
      data_end_ = at;
      break;
    }
    const std::uint64_t limit =
        opcode == Opcode::kChunk ? options_.max_chunk_bytes : options_.max_record_bytes;
    Record r;
    if (Status s = read_record(at, end, limit, r); !s) return s;
    if (opcode == Opcode::kDataEnd) {
      FieldReader f(r.content, Opcode::kDataEnd);
      const std::uint32_t expected = f.u32("data_section_crc");
      if (!f.ok()) return error(at, f.problem());
      if (options_.check_data_crc && expected != 0 && expected != crc) {
        return error(at, "data section CRC mismatch: Data End says " + std::to_string(expected) +
                             ", the bytes give " + std::to_string(crc));
      }
      data_end_ = at;
      break;
    }
    crc = crc32_update(crc, prefix);
    crc = crc32_update(crc, r.content);
    if (opcode == Opcode::kChunk) {
      if (Status s = walk_chunk_record(r, &count); !s) return s;
    } else if (Status s = add_record(opcode, r.content, {at, std::nullopt}, &count); !s) {
      return s;
    }
    at += kRecordPrefixBytes + r.content.size();
  }
  for (auto& [channel_id, times] : scanned_log_times_) std::sort(times.begin(), times.end());
  return Status::ok();
}

}  // namespace needlepick::record
