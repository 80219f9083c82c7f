// The MCAP records the reader parses, one function per record kind, from the specification's
// "Records" and "Serialization" sections (https://mcap.dev/spec), and the decompression of a
// Chunk's records ("" , zstd, lz4: registry.md). Every function takes the content of one record
// (after its opcode and length) and never reads past it: a field that runs past the end is a
// status naming the record and the field. Internal to record/: mcap_reader.cc's parts.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <string_view>

#include "core/status.h"
#include "record/mcap_format.h"
#include "record/mcap_reader.h"

namespace needlepick::record::mcap {

/// "Header (0x01)", or "opcode 0xNN" for a kind the specification does not name.
std::string opcode_text(Opcode op);

/// The little-endian integer at `p` (sizeof(T) bytes).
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

/// Schema (0x03).
Result<McapSchema> parse_schema(std::string_view content);
/// Channel (0x04).
Result<McapChannel> parse_channel(std::string_view content);
/// Message (0x05): data is the rest of the record; record_offset and chunk_offset are not set.
Result<McapMessage> parse_message(std::string_view content);
/// Statistics (0x0B).
Result<McapStatistics> parse_statistics(std::string_view content);

/// A Chunk Index (0x08) record.
struct ChunkIndex {
  std::uint64_t message_start_time_ns = 0;
  std::uint64_t message_end_time_ns = 0;
  std::uint64_t chunk_start_offset = 0;
  std::uint64_t chunk_length = 0;
  std::map<std::uint16_t, std::uint64_t> message_index_offsets;
  std::uint64_t message_index_length = 0;
  std::string compression;
  std::uint64_t compressed_size = 0;
  std::uint64_t uncompressed_size = 0;
};
Result<ChunkIndex> parse_chunk_index(std::string_view content);

/// Verifies and decompresses the records of a Chunk (0x06) record's content into `records_out`:
/// uncompressed_size at most `max_chunk_bytes`, the compression one this reader knows, the
/// decompressed size and (when not 0) uncompressed_crc as the chunk says. Returns "" when it
/// did, else what was wrong.
std::string decompress_chunk(std::string_view content, std::uint64_t max_chunk_bytes,
                             std::string& records_out);

/// Whether two records with the same id say the same.
bool same(const McapSchema& a, const McapSchema& b);
bool same(const McapChannel& a, const McapChannel& b);

}  // namespace needlepick::record::mcap
