// MCAP reader, from the specification at https://mcap.dev/spec (foxglove/mcap,
// website/docs/spec/index.md; compression formats from registry.md). Section and field names
// below are the specification's.
#include "record/mcap_reader.h"

#include <fcntl.h>
#include <lz4frame.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <limits>
#include <system_error>
#include <utility>

#include "record/mcap_format.h"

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

std::string opcode_text(Opcode op) {
  const auto opcode = static_cast<std::uint8_t>(op);
  static const char* const kNames[] = {"",           "Header",           "Footer",
                                       "Schema",     "Channel",          "Message",
                                       "Chunk",      "Message Index",    "Chunk Index",
                                       "Attachment", "Attachment Index", "Statistics",
                                       "Metadata",   "Metadata Index",   "Summary Offset",
                                       "Data End"};
  char hex[8];
  std::snprintf(hex, sizeof hex, "0x%02X", opcode);
  if (opcode >= 1 && opcode <= 0x0F) return std::string(kNames[opcode]) + " (" + hex + ")";
  return std::string("opcode ") + hex;
}

template <typename T>
T get_le(const char* p) {
  T value = 0;
  for (std::size_t i = 0; i < sizeof(T); ++i) {
    value |= static_cast<T>(static_cast<T>(static_cast<unsigned char>(p[i])) << (8 * i));
  }
  return value;
}

/// Reads the fields of one record's content in order ("Serialization"). The first field that
/// runs past the content is remembered; every later read returns zero values, and the caller
/// checks ok() once at the end.
class FieldReader {
 public:
  FieldReader(std::string_view content, Opcode opcode) : content_(content), opcode_(opcode) {}

  template <typename T>
  T integer(const char* field) {
    if (!take(sizeof(T), field)) return 0;
    const T value = get_le<T>(content_.data() + pos_);
    pos_ += sizeof(T);
    return value;
  }
  std::uint8_t u8(const char* field) { return integer<std::uint8_t>(field); }
  std::uint16_t u16(const char* field) { return integer<std::uint16_t>(field); }
  std::uint32_t u32(const char* field) { return integer<std::uint32_t>(field); }
  std::uint64_t u64(const char* field) { return integer<std::uint64_t>(field); }

  /// String, Array and Map: a uint32 byte length, then that many bytes.
  std::string_view prefixed32(const char* field) { return prefixed(u32(field), field); }
  /// uint64 length-prefixed Bytes.
  std::string_view prefixed64(const char* field) { return prefixed(u64(field), field); }
  std::string string(const char* field) { return std::string(prefixed32(field)); }

  std::map<std::string, std::string> string_map(const char* field) {
    std::map<std::string, std::string> map;
    FieldReader entries(prefixed32(field), opcode_);
    while (ok() && entries.ok() && !entries.at_end()) {
      std::string key = entries.string(field);
      std::string value = entries.string(field);
      if (entries.ok()) map[std::move(key)] = std::move(value);
    }
    adopt(entries);
    return map;
  }
  std::map<std::uint16_t, std::uint64_t> u16_u64_map(const char* field) {
    std::map<std::uint16_t, std::uint64_t> map;
    FieldReader entries(prefixed32(field), opcode_);
    while (ok() && entries.ok() && !entries.at_end()) {
      const std::uint16_t key = entries.u16(field);
      const std::uint64_t value = entries.u64(field);
      if (entries.ok()) map[key] = value;
    }
    adopt(entries);
    return map;
  }

  /// Everything not read yet (a Message's data).
  std::string_view rest() {
    const std::string_view r = content_.substr(std::min(pos_, content_.size()));
    pos_ = content_.size();
    return r;
  }
  bool at_end() const { return pos_ >= content_.size(); }
  bool ok() const { return failed_field_ == nullptr; }
  std::string problem() const {
    return opcode_text(opcode_) + " record: field '" + (failed_field_ ? failed_field_ : "") +
           "' runs past the end of its " + std::to_string(content_.size()) + "-byte content";
  }

 private:
  bool take(std::uint64_t n, const char* field) {
    if (!ok()) return false;
    if (n > content_.size() - pos_) {
      failed_field_ = field;
      return false;
    }
    return true;
  }
  std::string_view prefixed(std::uint64_t length, const char* field) {
    if (!take(length, field)) return {};
    const std::string_view v = content_.substr(pos_, static_cast<std::size_t>(length));
    pos_ += static_cast<std::size_t>(length);
    return v;
  }
  void adopt(const FieldReader& inner) {
    if (ok() && !inner.ok()) failed_field_ = inner.failed_field_;
  }

  std::string_view content_;
  Opcode opcode_;
  std::size_t pos_ = 0;
  const char* failed_field_ = nullptr;
};

Result<McapSchema> parse_schema(std::string_view content) {
  FieldReader f(content, Opcode::kSchema);
  McapSchema s;
  s.id = f.u16("id");
  s.name = f.string("name");
  s.encoding = f.string("encoding");
  s.data = std::string(f.prefixed32("data"));
  if (!f.ok()) return Status(StatusCode::kInvalidArgument, f.problem());
  return s;
}

Result<McapChannel> parse_channel(std::string_view content) {
  FieldReader f(content, Opcode::kChannel);
  McapChannel c;
  c.id = f.u16("id");
  c.schema_id = f.u16("schema_id");
  c.topic = f.string("topic");
  c.message_encoding = f.string("message_encoding");
  c.metadata = f.string_map("metadata");
  if (!f.ok()) return Status(StatusCode::kInvalidArgument, f.problem());
  return c;
}

Result<McapMessage> parse_message(std::string_view content) {
  // "The Footer and Message records will not be extended": data is the rest of the record.
  if (content.size() < kMessageFixedBytes) {
    return Status(StatusCode::kInvalidArgument, "Message record of " +
                                                    std::to_string(content.size()) +
                                                    " bytes is shorter than its fixed fields (" +
                                                    std::to_string(kMessageFixedBytes) + ")");
  }
  FieldReader f(content, Opcode::kMessage);
  McapMessage m;
  m.channel_id = f.u16("channel_id");
  m.sequence = f.u32("sequence");
  m.log_time_ns = f.u64("log_time");
  m.publish_time_ns = f.u64("publish_time");
  m.data = std::string(f.rest());
  return m;
}

bool same(const McapSchema& a, const McapSchema& b) {
  return a.name == b.name && a.encoding == b.encoding && a.data == b.data;
}
bool same(const McapChannel& a, const McapChannel& b) {
  return a.schema_id == b.schema_id && a.topic == b.topic &&
         a.message_encoding == b.message_encoding && a.metadata == b.metadata;
}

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
      case Opcode::kSchema: {
        Result<McapSchema> schema = parse_schema(r.content);
        if (!schema) return error(at, schema.status().message());
        if (Status s = add_schema(*schema, at); !s) return s;
        break;
      }
      case Opcode::kChannel: {
        Result<McapChannel> channel = parse_channel(r.content);
        if (!channel) return error(at, channel.status().message());
        if (Status s = add_channel(*channel, at); !s) return s;
        break;
      }
      case Opcode::kStatistics: {
        FieldReader f(r.content, Opcode::kStatistics);
        McapStatistics st;
        st.message_count = f.u64("message_count");
        st.schema_count = f.u16("schema_count");
        st.channel_count = f.u32("channel_count");
        st.attachment_count = f.u32("attachment_count");
        st.metadata_count = f.u32("metadata_count");
        st.chunk_count = f.u32("chunk_count");
        st.message_start_time_ns = f.u64("message_start_time");
        st.message_end_time_ns = f.u64("message_end_time");
        st.channel_message_counts = f.u16_u64_map("channel_message_counts");
        if (!f.ok()) return error(at, f.problem());
        statistics_ = std::move(st);
        break;
      }
      case Opcode::kChunkIndex: {
        FieldReader f(r.content, Opcode::kChunkIndex);
        ChunkIndex c;
        c.message_start_time_ns = f.u64("message_start_time");
        c.message_end_time_ns = f.u64("message_end_time");
        c.chunk_start_offset = f.u64("chunk_start_offset");
        c.chunk_length = f.u64("chunk_length");
        c.message_index_offsets = f.u16_u64_map("message_index_offsets");
        c.message_index_length = f.u64("message_index_length");
        c.compression = f.string("compression");
        c.compressed_size = f.u64("compressed_size");
        c.uncompressed_size = f.u64("uncompressed_size");
        if (!f.ok()) return error(at, f.problem());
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

Status McapReader::decompress_chunk(const Record& record, std::string& records_out) const {
  FieldReader f(record.content, Opcode::kChunk);
  (void)f.u64("message_start_time");
  (void)f.u64("message_end_time");
  const std::uint64_t uncompressed_size = f.u64("uncompressed_size");
  const std::uint32_t uncompressed_crc = f.u32("uncompressed_crc");
  const std::string compression = f.string("compression");
  const std::string_view records = f.prefixed64("records");
  if (!f.ok()) return error(record.offset, f.problem());
  if (uncompressed_size > options_.max_chunk_bytes) {
    return error(record.offset, "chunk of " + std::to_string(uncompressed_size) +
                                    " bytes uncompressed exceeds the reader's limit of " +
                                    std::to_string(options_.max_chunk_bytes));
  }
  const auto size = static_cast<std::size_t>(uncompressed_size);
  if (compression.empty()) {
    if (records.size() != uncompressed_size) {
      return error(record.offset, "uncompressed chunk holds " + std::to_string(records.size()) +
                                      " bytes of records, its uncompressed_size says " +
                                      std::to_string(uncompressed_size));
    }
    records_out.assign(records);
  } else if (compression == "zstd") {
    records_out.resize(size);
    const std::size_t n = ZSTD_decompress(records_out.data(), size, records.data(), records.size());
    if (ZSTD_isError(n) != 0) {
      return error(record.offset,
                   std::string("zstd chunk does not decompress: ") + ZSTD_getErrorName(n));
    }
    if (n != size) {
      return error(record.offset, "zstd chunk decompresses to " + std::to_string(n) +
                                      " bytes, its uncompressed_size says " +
                                      std::to_string(uncompressed_size));
    }
  } else if (compression == "lz4") {
    // The LZ4 frame format (what the MCAP libraries write), one or more frames.
    records_out.resize(size);
    LZ4F_dctx* context = nullptr;
    if (LZ4F_isError(LZ4F_createDecompressionContext(&context, LZ4F_VERSION)) != 0) {
      return error(record.offset, "cannot create an lz4 decompression context");
    }
    std::size_t in = 0, out = 0, hint = 1;
    std::string problem;
    while (in < records.size()) {
      std::size_t in_size = records.size() - in;
      std::size_t out_size = size - out;
      hint = LZ4F_decompress(context, records_out.data() + out, &out_size, records.data() + in,
                             &in_size, nullptr);
      if (LZ4F_isError(hint) != 0) {
        problem = std::string("lz4 chunk does not decompress: ") + LZ4F_getErrorName(hint);
        break;
      }
      in += in_size;
      out += out_size;
      if (in_size == 0 && out_size == 0) {
        problem = "lz4 chunk decompresses to more than its uncompressed_size (" +
                  std::to_string(uncompressed_size) + " bytes)";
        break;
      }
    }
    LZ4F_freeDecompressionContext(context);
    if (problem.empty() && hint != 0) {
      problem = out == size ? "lz4 chunk decompresses to more than its uncompressed_size (" +
                                  std::to_string(uncompressed_size) + " bytes)"
                            : std::string("lz4 chunk ends inside a frame");
    }
    if (problem.empty() && out != size) {
      problem = "lz4 chunk decompresses to " + std::to_string(out) +
                " bytes, its uncompressed_size says " + std::to_string(uncompressed_size);
    }
    if (!problem.empty()) return error(record.offset, problem);
  } else {
    return error(record.offset, "chunk compressed with '" + compression +
                                    "', which this reader does not read (it reads \"\", zstd "
                                    "and lz4)");
  }
  if (uncompressed_crc != 0) {
    const std::uint32_t crc = crc32_update(0, records_out);
    if (crc != uncompressed_crc) {
      return error(record.offset, "chunk CRC mismatch: uncompressed_crc says " +
                                      std::to_string(uncompressed_crc) + ", the records give " +
                                      std::to_string(crc));
    }
  }
  return Status::ok();
}

Status McapReader::walk_chunk(std::uint64_t chunk_offset, std::string_view records,
                              const std::function<void(McapMessage&&)>* on_message) {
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
    if (opcode == Opcode::kSchema) {
      Result<McapSchema> schema = parse_schema(content);
      if (!schema) return fail(at, schema.status().message());
      if (Status s = add_schema(*schema, chunk_offset); !s) return s;
    } else if (opcode == Opcode::kChannel) {
      Result<McapChannel> channel = parse_channel(content);
      if (!channel) return fail(at, channel.status().message());
      if (Status s = add_channel(*channel, chunk_offset); !s) return s;
    } else if (opcode == Opcode::kMessage) {
      Result<McapMessage> message = parse_message(content);
      if (!message) return fail(at, message.status().message());
      if (!channels_.count(message->channel_id)) {
        return fail(at, "Message on channel " + std::to_string(message->channel_id) +
                            ", which no earlier Channel record defines");
      }
      if (on_message != nullptr) {
        McapMessage m = std::move(message).value();
        m.record_offset = at;
        m.chunk_offset = chunk_offset;
        (*on_message)(std::move(m));
      }
    }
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
  const std::function<void(McapMessage &&)> count = [this](McapMessage&& m) {
    ++scanned_counts_[m.channel_id];
    scanned_log_times_[m.channel_id].push_back(m.log_time_ns);
  };
  std::string records;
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
    if (opcode == Opcode::kSchema) {
      Result<McapSchema> schema = parse_schema(r.content);
      if (!schema) return error(at, schema.status().message());
      if (Status s = add_schema(*schema, at); !s) return s;
    } else if (opcode == Opcode::kChannel) {
      Result<McapChannel> channel = parse_channel(r.content);
      if (!channel) return error(at, channel.status().message());
      if (Status s = add_channel(*channel, at); !s) return s;
    } else if (opcode == Opcode::kMessage) {
      Result<McapMessage> message = parse_message(r.content);
      if (!message) return error(at, message.status().message());
      if (!channels_.count(message->channel_id)) {
        return error(at, "Message on channel " + std::to_string(message->channel_id) +
                             ", which no earlier Channel record defines");
      }
      count(std::move(message).value());
    } else if (opcode == Opcode::kChunk) {
      if (Status s = decompress_chunk(r, records); !s) return s;
      if (Status s = walk_chunk(at, records, &count); !s) return s;
    }
    at += kRecordPrefixBytes + r.content.size();
  }
  for (auto& [channel_id, times] : scanned_log_times_) std::sort(times.begin(), times.end());
  return Status::ok();
}

const McapChannel* McapReader::channel(std::string_view topic) const {
  for (const auto& [id, c] : channels_) {
    if (c.topic == topic) return &c;
  }
  return nullptr;
}

Result<std::uint64_t> McapReader::message_count(std::uint16_t channel_id) {
  if (!summary_used_) {
    const auto it = scanned_counts_.find(channel_id);
    return it == scanned_counts_.end() ? std::uint64_t{0} : it->second;
  }
  if (statistics_ && !statistics_->channel_message_counts.empty()) {
    const auto it = statistics_->channel_message_counts.find(channel_id);
    return it == statistics_->channel_message_counts.end() ? std::uint64_t{0} : it->second;
  }
  Result<std::vector<std::uint64_t>> times = log_times(channel_id);
  if (!times) return times.status();
  return static_cast<std::uint64_t>(times->size());
}

Result<std::vector<std::uint64_t>> McapReader::log_times(std::uint16_t channel_id) {
  if (!summary_used_ || chunk_indexes_.empty()) {
    if (summary_used_) {
      // A summary without Chunk Indexes: the messages are outside chunks; read them.
      std::vector<std::uint64_t> times;
      const std::set<std::uint16_t> saved = wanted_;
      rewind({channel_id});
      for (;;) {
        Result<std::optional<McapMessage>> m = next();
        if (!m) return m.status();
        if (!m->has_value()) break;
        times.push_back((*m)->log_time_ns);
      }
      rewind(saved);
      std::sort(times.begin(), times.end());
      return times;
    }
    const auto it = scanned_log_times_.find(channel_id);
    return it == scanned_log_times_.end() ? std::vector<std::uint64_t>{} : it->second;
  }
  std::vector<std::uint64_t> times;
  std::string records;
  const std::function<void(McapMessage &&)> collect = [&](McapMessage&& m) {
    if (m.channel_id == channel_id) times.push_back(m.log_time_ns);
  };
  for (const ChunkIndex& c : chunk_indexes_) {
    if (c.message_index_offsets.empty()) {
      // No message index for this chunk: read it.
      Record r;
      if (Status s = read_record(c.chunk_start_offset, data_end_, options_.max_chunk_bytes, r);
          !s) {
        return s;
      }
      if (r.opcode != Opcode::kChunk) {
        return error(c.chunk_start_offset,
                     "a Chunk Index points at a " + opcode_text(r.opcode) + " record, not a Chunk");
      }
      if (Status s = decompress_chunk(r, records); !s) return s;
      if (Status s = walk_chunk(c.chunk_start_offset, records, &collect); !s) return s;
      continue;
    }
    const auto it = c.message_index_offsets.find(channel_id);
    if (it == c.message_index_offsets.end()) continue;
    Record r;
    if (Status s = read_record(it->second, data_end_, options_.max_record_bytes, r); !s) return s;
    FieldReader f(r.content, Opcode::kMessageIndex);
    const std::uint16_t id = f.u16("channel_id");
    FieldReader entries(f.prefixed32("records"), Opcode::kMessageIndex);
    if (!f.ok()) return error(it->second, f.problem());
    if (r.opcode != Opcode::kMessageIndex || id != channel_id) {
      return error(it->second, "the Chunk Index of the chunk at offset " +
                                   std::to_string(c.chunk_start_offset) + " points at a " +
                                   opcode_text(r.opcode) + " record of channel " +
                                   std::to_string(id) + ", not the Message Index of channel " +
                                   std::to_string(channel_id));
    }
    while (!entries.at_end()) {
      const std::uint64_t log_time = entries.u64("records");
      (void)entries.u64("records");  // the offset in the chunk
      if (!entries.ok()) return error(it->second, entries.problem());
      times.push_back(log_time);
    }
  }
  std::sort(times.begin(), times.end());
  return times;
}

void McapReader::rewind(const std::set<std::uint16_t>& channel_ids) {
  wanted_ = channel_ids;
  next_chunk_ = 0;
  next_offset_ = data_begin_;
  pending_.clear();
  pending_next_ = 0;
  failed_ = Status::ok();
}

Result<std::optional<McapMessage>> McapReader::next() {
  if (!failed_) return failed_;
  while (pending_next_ >= pending_.size()) {
    pending_.clear();
    pending_next_ = 0;
    if (cursor_done()) return std::optional<McapMessage>{};
    if (Status s = load_next_block(); !s) {
      failed_ = s;
      return s;
    }
  }
  return std::optional<McapMessage>{std::move(pending_[pending_next_++])};
}

bool McapReader::indexed_cursor() const { return summary_used_ && !chunk_indexes_.empty(); }

bool McapReader::cursor_done() const {
  return indexed_cursor() ? next_chunk_ >= chunk_indexes_.size() : next_offset_ >= data_end_;
}

Status McapReader::load_next_block() {
  if (!indexed_cursor()) return load_linear_block();
  // The chunks by the index, skipping those that hold none of the channels asked for.
  while (next_chunk_ < chunk_indexes_.size()) {
    const ChunkIndex& c = chunk_indexes_[next_chunk_++];
    const bool skip = !wanted_.empty() && !c.message_index_offsets.empty() &&
                      std::none_of(wanted_.begin(), wanted_.end(), [&](std::uint16_t id) {
                        return c.message_index_offsets.count(id) != 0;
                      });
    if (!skip) return load_chunk_messages(c.chunk_start_offset);
  }
  return Status::ok();
}

Status McapReader::load_chunk_messages(std::uint64_t chunk_offset) {
  Record r;
  if (Status s = read_record(chunk_offset, data_end_, options_.max_chunk_bytes, r); !s) {
    return s;
  }
  if (r.opcode != Opcode::kChunk) {
    return error(chunk_offset,
                 "a Chunk Index points at a " + opcode_text(r.opcode) + " record, not a Chunk");
  }
  std::string records;
  if (Status s = decompress_chunk(r, records); !s) return s;
  const std::function<void(McapMessage &&)> keep = [this](McapMessage&& m) {
    if (wanted_.empty() || wanted_.count(m.channel_id)) pending_.push_back(std::move(m));
  };
  return walk_chunk(chunk_offset, records, &keep);
}

Status McapReader::load_linear_block() {
  // One record of the data section: a Message outside chunks, or a chunk's messages.
  while (next_offset_ < data_end_ && pending_.empty()) {
    const std::uint64_t at = next_offset_;
    std::string prefix;
    if (Status s = read_at(at, kRecordPrefixBytes, prefix); !s) return s;
    const auto opcode = static_cast<Opcode>(prefix[0]);
    const std::uint64_t limit =
        opcode == Opcode::kChunk ? options_.max_chunk_bytes : options_.max_record_bytes;
    Record r;
    if (Status s = read_record(at, data_end_, limit, r); !s) return s;
    next_offset_ = at + kRecordPrefixBytes + r.content.size();
    if (opcode == Opcode::kSchema) {
      Result<McapSchema> schema = parse_schema(r.content);
      if (!schema) return error(at, schema.status().message());
      if (Status s = add_schema(*schema, at); !s) return s;
    } else if (opcode == Opcode::kChannel) {
      Result<McapChannel> channel = parse_channel(r.content);
      if (!channel) return error(at, channel.status().message());
      if (Status s = add_channel(*channel, at); !s) return s;
    } else if (opcode == Opcode::kMessage) {
      Result<McapMessage> message = parse_message(r.content);
      if (!message) return error(at, message.status().message());
      if (!channels_.count(message->channel_id)) {
        return error(at, "Message on channel " + std::to_string(message->channel_id) +
                             ", which no earlier Channel record defines");
      }
      if (wanted_.empty() || wanted_.count(message->channel_id)) {
        McapMessage m = std::move(message).value();
        m.record_offset = at;
        pending_.push_back(std::move(m));
      }
    } else if (opcode == Opcode::kChunk) {
      std::string records;
      if (Status s = decompress_chunk(r, records); !s) return s;
      const std::function<void(McapMessage &&)> keep = [this](McapMessage&& m) {
        if (wanted_.empty() || wanted_.count(m.channel_id)) pending_.push_back(std::move(m));
      };
      if (Status s = walk_chunk(at, records, &keep); !s) return s;
    }
  }
  return Status::ok();
}

}  // namespace needlepick::record
