// What McapWriter and McapReader share of the MCAP format (https://mcap.dev/spec, foxglove/mcap
// website/docs/spec/index.md): the magic, the record opcodes, fixed record sizes and the CRC.
// Private to the record library.
#pragma once

#include <zlib.h>

#include <cstdint>
#include <string_view>

namespace needlepick::record::mcap {

// "Magic": 0x89, M, C, A, P, major version '0', \r, \n — at both ends of the file.
inline constexpr std::string_view kMagic{"\x89MCAP0\r\n", 8};

// "Records": every opcode of major version 0. 0x00 is not a valid opcode.
enum class Opcode : std::uint8_t {
  kHeader = 0x01,
  kFooter = 0x02,
  kSchema = 0x03,
  kChannel = 0x04,
  kMessage = 0x05,
  kChunk = 0x06,
  kMessageIndex = 0x07,
  kChunkIndex = 0x08,
  kAttachment = 0x09,
  kAttachmentIndex = 0x0A,
  kStatistics = 0x0B,
  kMetadata = 0x0C,
  kMetadataIndex = 0x0D,
  kSummaryOffset = 0x0E,
  kDataEnd = 0x0F,
};

// Bytes before a record's content: the opcode (1) and the uint64 content length (8).
inline constexpr std::uint64_t kRecordPrefixBytes = 1 + 8;
// Message record content before its data: channel_id, sequence, log_time, publish_time.
inline constexpr std::uint64_t kMessageFixedBytes = 2 + 4 + 8 + 8;
// Footer content: summary_start, summary_offset_start, summary_crc.
inline constexpr std::uint64_t kFooterContentBytes = 8 + 8 + 4;

/// CRC-32 (zlib's, the one the format uses) of `bytes` continued from `crc`. crc32_z takes a
/// size_t length, so records above 4 GiB need no splitting.
inline std::uint32_t crc32_update(std::uint32_t crc, std::string_view bytes) {
  return static_cast<std::uint32_t>(
      crc32_z(crc, reinterpret_cast<const Bytef*>(bytes.data()), bytes.size()));
}

}  // namespace needlepick::record::mcap
