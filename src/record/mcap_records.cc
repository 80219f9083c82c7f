#include "record/mcap_records.h"

#include <lz4frame.h>
#include <zstd.h>

#include <cstdio>

namespace needlepick::record::mcap {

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

Result<McapStatistics> parse_statistics(std::string_view content) {
  FieldReader f(content, Opcode::kStatistics);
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
  if (!f.ok()) return Status(StatusCode::kInvalidArgument, f.problem());
  return st;
}

Result<ChunkIndex> parse_chunk_index(std::string_view content) {
  FieldReader f(content, Opcode::kChunkIndex);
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
  if (!f.ok()) return Status(StatusCode::kInvalidArgument, f.problem());
  return c;
}

std::string decompress_chunk(std::string_view content, std::uint64_t max_chunk_bytes,
                             std::string& records_out) {
  FieldReader f(content, Opcode::kChunk);
  (void)f.u64("message_start_time");
  (void)f.u64("message_end_time");
  const std::uint64_t uncompressed_size = f.u64("uncompressed_size");
  const std::uint32_t uncompressed_crc = f.u32("uncompressed_crc");
  const std::string compression = f.string("compression");
  const std::string_view records = f.prefixed64("records");
  if (!f.ok()) return f.problem();
  if (uncompressed_size > max_chunk_bytes) {
    return "chunk of " + std::to_string(uncompressed_size) +
           " bytes uncompressed exceeds the reader's limit of " + std::to_string(max_chunk_bytes);
  }
  const auto size = static_cast<std::size_t>(uncompressed_size);
  if (compression.empty()) {
    if (records.size() != uncompressed_size) {
      return "uncompressed chunk holds " + std::to_string(records.size()) +
             " bytes of records, its uncompressed_size says " + std::to_string(uncompressed_size);
    }
    records_out.assign(records);
  } else if (compression == "zstd") {
    records_out.resize(size);
    const std::size_t n = ZSTD_decompress(records_out.data(), size, records.data(), records.size());
    if (ZSTD_isError(n) != 0) {
      return std::string("zstd chunk does not decompress: ") + ZSTD_getErrorName(n);
    }
    if (n != size) {
      return "zstd chunk decompresses to " + std::to_string(n) +
             " bytes, its uncompressed_size says " + std::to_string(uncompressed_size);
    }
  } else if (compression == "lz4") {
    // The LZ4 frame format (what the MCAP libraries write), one or more frames.
    records_out.resize(size);
    LZ4F_dctx* context = nullptr;
    if (LZ4F_isError(LZ4F_createDecompressionContext(&context, LZ4F_VERSION)) != 0) {
      return "cannot create an lz4 decompression context";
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
    if (!problem.empty()) return problem;
  } else {
    return "chunk compressed with '" + compression +
           "', which this reader does not read (it reads \"\", zstd "
           "and lz4)";
  }
  if (uncompressed_crc != 0) {
    const std::uint32_t crc = crc32_update(0, records_out);
    if (crc != uncompressed_crc) {
      return "chunk CRC mismatch: uncompressed_crc says " + std::to_string(uncompressed_crc) +
             ", the records give " + std::to_string(crc);
    }
  }
  return "";
}

bool same(const McapSchema& a, const McapSchema& b) {
  return a.name == b.name && a.encoding == b.encoding && a.data == b.data;
}
bool same(const McapChannel& a, const McapChannel& b) {
  return a.schema_id == b.schema_id && a.topic == b.topic &&
         a.message_encoding == b.message_encoding && a.metadata == b.metadata;
}

}  // namespace needlepick::record::mcap
