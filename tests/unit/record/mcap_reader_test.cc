// The MCAP reader: files of our writer read back exactly (with their summary, without it, cut
// short), files laid out as other writers do (messages outside chunks, channels inside them, no
// Data End, zstd and lz4 chunks), and damaged files refused with the offset of the damage.
// tests/integration/mcap_interop_test.mjs has it read files of Foxglove's own writer.
#include "record/mcap_reader.h"

#include <lz4frame.h>
#include <unistd.h>
#include <zlib.h>
#include <zstd.h>

#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "record/mcap_writer.h"
#include "support/temp_dir.h"

using namespace needlepick;
using namespace needlepick::record;

using needlepick::testing::read_bytes;
using needlepick::testing::TempDir;

namespace {

struct Written {
  std::uint16_t channel;
  std::uint32_t sequence;
  std::uint64_t log_time_ns;
  std::string data;
};

/// A recording of three channels, 300 messages, small chunks (several of them), one channel
/// without messages.
std::vector<Written> write_recording(const std::filesystem::path& path) {
  McapWriter writer;
  REQUIRE(writer.open(path, {.profile = "", .library = "test", .chunk_size_bytes = 2000}));
  const std::uint16_t json_schema = writer.add_schema("demo.Pose", "jsonschema", "{}").value();
  const std::uint16_t image_schema =
      writer.add_schema("foxglove.CompressedImage", "jsonschema", "{\"type\":\"object\"}").value();
  const std::uint16_t pose = writer.add_channel(json_schema, "/pose", "json").value();
  const std::uint16_t image =
      writer.add_channel(image_schema, "/image", "json", {{"k", "v"}}).value();
  REQUIRE(writer.add_channel(0, "/silent", "json").value() == 2);
  std::vector<Written> written;
  for (std::uint32_t i = 0; i < 300; ++i) {
    const bool is_image = i % 3 == 0;
    Written w{is_image ? image : pose, i, 1'000'000'000ULL + i * 1000ULL,
              is_image ? std::string(100 + i, static_cast<char>('a' + i % 26))
                       : "{\"i\":" + std::to_string(i) + "}"};
    REQUIRE(writer.write_message(w.channel, w.sequence, w.log_time_ns, w.log_time_ns + 7, w.data));
    written.push_back(std::move(w));
  }
  REQUIRE(writer.close());
  return written;
}

std::vector<McapMessage> read_all(McapReader& reader) {
  std::vector<McapMessage> out;
  for (;;) {
    Result<std::optional<McapMessage>> m = reader.next();
    REQUIRE(m.is_ok());
    if (!m->has_value()) break;
    out.push_back(**m);
  }
  return out;
}

void check_same(const std::vector<McapMessage>& read, const std::vector<Written>& written) {
  REQUIRE(read.size() == written.size());
  for (std::size_t i = 0; i < read.size(); ++i) {
    CHECK(read[i].channel_id == written[i].channel);
    CHECK(read[i].sequence == written[i].sequence);
    CHECK(read[i].log_time_ns == written[i].log_time_ns);
    CHECK(read[i].publish_time_ns == written[i].log_time_ns + 7);
    CHECK(read[i].data == written[i].data);
  }
}

std::string error_of(const std::string& bytes, const McapReaderOptions& options = {}) {
  Result<std::unique_ptr<McapReader>> r = McapReader::open_bytes(bytes, "damaged.mcap", options);
  if (!r) return r.status().message();
  // Opened: the damage may be in a chunk read later.
  for (;;) {
    Result<std::optional<McapMessage>> m = (*r)->next();
    if (!m) return m.status().message();
    if (!m->has_value()) return "";
  }
}

// A record serializer written from the specification, for files laid out as other writers do.
template <typename T>
void put(std::string& out, T value) {
  for (std::size_t i = 0; i < sizeof(T); ++i) out.push_back(static_cast<char>(value >> (8 * i)));
}
void put_string(std::string& out, std::string_view s) {
  put(out, static_cast<std::uint32_t>(s.size()));
  out.append(s);
}
std::string record(std::uint8_t opcode, const std::string& content) {
  std::string r(1, static_cast<char>(opcode));
  put(r, static_cast<std::uint64_t>(content.size()));
  return r + content;
}
std::string schema_record(std::uint16_t id, std::string_view name) {
  std::string c;
  put(c, id);
  put_string(c, name);
  put_string(c, "jsonschema");
  put_string(c, "{}");
  return record(0x03, c);
}
std::string channel_record(std::uint16_t id, std::uint16_t schema, std::string_view topic) {
  std::string c;
  put(c, id);
  put(c, schema);
  put_string(c, topic);
  put_string(c, "json");
  put(c, std::uint32_t{0});  // metadata: empty map
  return record(0x04, c);
}
std::string message_record(std::uint16_t channel, std::uint32_t seq, std::uint64_t t,
                           std::string_view data) {
  std::string c;
  put(c, channel);
  put(c, seq);
  put(c, t);
  put(c, t);
  c.append(data);
  return record(0x05, c);
}
std::uint32_t crc(std::string_view s) {
  return static_cast<std::uint32_t>(crc32_z(0, reinterpret_cast<const Bytef*>(s.data()), s.size()));
}
std::string chunk_record(const std::string& records, const std::string& compression,
                         const std::string& stored, std::uint32_t records_crc) {
  std::string c;
  put(c, std::uint64_t{0});
  put(c, std::uint64_t{0});
  put(c, static_cast<std::uint64_t>(records.size()));
  put(c, records_crc);
  put_string(c, compression);
  put(c, static_cast<std::uint64_t>(stored.size()));
  c.append(stored);
  return record(0x06, c);
}
const std::string kMagic{"\x89MCAP0\r\n", 8};
std::string header_record() {
  std::string c;
  put_string(c, "");
  put_string(c, "hand-made");
  return record(0x01, c);
}
/// Magic, Header, `data`, then (when `data_end`) a Data End with the data section's CRC, and a
/// Footer without summary, and the magic.
std::string file_of(const std::string& data, bool data_end = true) {
  std::string file = kMagic + header_record() + data;
  if (data_end) {
    std::string c;
    put(c, crc(file));
    file += record(0x0F, c);
  }
  std::string footer;
  put(footer, std::uint64_t{0});
  put(footer, std::uint64_t{0});
  put(footer, std::uint32_t{0});
  return file + record(0x02, footer) + kMagic;
}

}  // namespace

TEST_CASE("mcap reader reads back what the writer wrote, through its summary", "[record][mcap]") {
  TempDir dir("mcap_reader_test");
  const auto path = dir / "a.mcap";
  const std::vector<Written> written = write_recording(path);
  Result<std::unique_ptr<McapReader>> opened = McapReader::open(path);
  REQUIRE(opened.is_ok());
  McapReader& reader = **opened;
  CHECK(reader.has_summary());
  CHECK(reader.truncation().empty());
  CHECK(reader.library() == "test");
  REQUIRE(reader.schemas().size() == 2);
  CHECK(reader.schemas().at(2).name == "foxglove.CompressedImage");
  CHECK(reader.schemas().at(2).data == "{\"type\":\"object\"}");
  REQUIRE(reader.channels().size() == 3);
  REQUIRE(reader.channel("/image") != nullptr);
  CHECK(reader.channel("/image")->metadata.at("k") == "v");
  CHECK(reader.channel("/nothing") == nullptr);
  REQUIRE(reader.statistics().has_value());
  CHECK(reader.statistics()->message_count == 300);
  CHECK(reader.statistics()->chunk_count > 5);
  CHECK(reader.message_count(0).value() == 200);
  CHECK(reader.message_count(1).value() == 100);
  CHECK(reader.message_count(2).value() == 0);

  check_same(read_all(reader), written);

  SECTION("one channel, and its log times from the message indexes") {
    reader.rewind({1});
    std::vector<Written> images;
    for (const Written& w : written) {
      if (w.channel == 1) images.push_back(w);
    }
    check_same(read_all(reader), images);
    const std::vector<std::uint64_t> times = reader.log_times(1).value();
    REQUIRE(times.size() == 100);
    CHECK(times.front() == images.front().log_time_ns);
    CHECK(times.back() == images.back().log_time_ns);
    CHECK(reader.log_times(2).value().empty());
  }
  SECTION("the same messages when the summary is ignored") {
    Result<std::unique_ptr<McapReader>> scanned = McapReader::open(path, {.ignore_summary = true});
    REQUIRE(scanned.is_ok());
    CHECK_FALSE((*scanned)->has_summary());
    CHECK((*scanned)->truncation().empty());
    CHECK((*scanned)->channels().size() == 3);
    CHECK((*scanned)->message_count(1).value() == 100);
    CHECK((*scanned)->log_times(1).value() == reader.log_times(1).value());
    check_same(read_all(**scanned), written);
  }
}

TEST_CASE("mcap reader reads a recording that stopped without its summary", "[record][mcap]") {
  TempDir dir("mcap_reader_test");
  const auto path = dir / "a.mcap";
  const std::vector<Written> written = write_recording(path);
  const std::string bytes = read_bytes(path);

  SECTION("cut inside the summary: every message, found by scanning") {
    // Where the summary begins: the Footer's summary_start.
    const std::size_t footer = bytes.size() - 8 - 29;
    std::uint64_t summary_start = 0;
    for (int i = 0; i < 8; ++i) {
      summary_start |= static_cast<std::uint64_t>(static_cast<unsigned char>(bytes[footer + 9 + i]))
                       << (8 * i);
    }
    Result<std::unique_ptr<McapReader>> r =
        McapReader::open_bytes(bytes.substr(0, summary_start + 20), "cut.mcap");
    REQUIRE(r.is_ok());
    CHECK_FALSE((*r)->has_summary());
    CHECK((*r)->truncation().empty());  // it reached Data End
    check_same(read_all(**r), written);
  }
  SECTION("cut inside a chunk: the messages of the chunks before it") {
    Result<std::unique_ptr<McapReader>> r =
        McapReader::open_bytes(bytes.substr(0, bytes.size() / 2), "cut.mcap");
    REQUIRE(r.is_ok());
    CHECK_FALSE((*r)->has_summary());
    CHECK_THAT((*r)->truncation(), Catch::Contains("the file ends"));
    const std::vector<McapMessage> read = read_all(**r);
    REQUIRE(read.size() > 50);
    REQUIRE(read.size() < 250);
    check_same(read, std::vector<Written>(written.begin(), written.begin() + read.size()));
    CHECK((*r)->message_count(0).value() + (*r)->message_count(1).value() == read.size());
  }
  SECTION("cut inside the header: an error") {
    CHECK_THAT(error_of(bytes.substr(0, 12)),
               Catch::Contains("needs 9 bytes") && Catch::Contains("damaged.mcap"));
  }
}

TEST_CASE("mcap reader refuses damaged files, naming what and where", "[record][mcap]") {
  TempDir dir("mcap_reader_test");
  const auto path = dir / "a.mcap";
  (void)write_recording(path);
  const std::string bytes = read_bytes(path);

  CHECK_THAT(error_of(""), Catch::Contains("not an MCAP file"));
  CHECK_THAT(error_of("hello world, not mcap"), Catch::Contains("not an MCAP file"));
  std::string v1 = bytes;
  v1[5] = '1';
  CHECK_THAT(error_of(v1), Catch::Contains("major version '1'"));

  // The first chunk: after the Header, the two Schemas and three Channels (the writer puts
  // none of them in chunks).
  std::size_t chunk = 8;
  while (bytes[chunk] != '\x06') {
    std::uint64_t length = 0;
    for (int i = 0; i < 8; ++i) {
      length |= static_cast<std::uint64_t>(static_cast<unsigned char>(bytes[chunk + 1 + i]))
                << (8 * i);
    }
    chunk += 9 + length;
    REQUIRE(chunk < bytes.size());
  }
  SECTION("a flipped byte in a chunk's records") {
    std::string damaged = bytes;
    damaged[chunk + 200] ^= 0x40;
    // Opening a complete file checks the data section CRC first, then reading the chunk its CRC.
    CHECK_THAT(error_of(damaged), Catch::Contains("data section CRC mismatch"));
    CHECK_THAT(error_of(damaged, {.check_data_crc = false}),
               Catch::Contains("chunk CRC mismatch") &&
                   Catch::Contains("at offset " + std::to_string(chunk)));
    // Without the summary the scan meets the chunk before Data End.
    CHECK_THAT(error_of(damaged, {.ignore_summary = true}),
               Catch::Contains("chunk CRC mismatch") &&
                   Catch::Contains("at offset " + std::to_string(chunk)));
  }
  SECTION("a record length beyond the file") {
    std::string damaged = bytes;
    damaged[chunk + 8] = '\x7f';  // the length's top byte
    // Read through the index (the data section CRC left out: it would see the change first).
    CHECK_THAT(error_of(damaged, {.check_data_crc = false}),
               Catch::Contains("Chunk (0x06) record claims") &&
                   Catch::Contains("at offset " + std::to_string(chunk)));
    // Scanned, the record runs past the end of the file as in a recording that stopped there.
    Result<std::unique_ptr<McapReader>> scanned =
        McapReader::open_bytes(damaged, "damaged.mcap", {.ignore_summary = true});
    REQUIRE(scanned.is_ok());
    CHECK_THAT((*scanned)->truncation(),
               Catch::Contains("record at offset " + std::to_string(chunk)));
    CHECK(read_all(**scanned).empty());
  }
  SECTION("a flipped byte in the summary") {
    std::string damaged = bytes;
    damaged[bytes.size() - 8 - 29 - 10] ^= 0x01;  // in the Summary Offset section
    CHECK_THAT(error_of(damaged), Catch::Contains("summary CRC mismatch"));
  }
  SECTION("a flipped byte outside chunks, caught by the data section CRC") {
    std::string damaged = bytes;
    const std::size_t name = bytes.find("demo.Pose");
    REQUIRE(name != std::string::npos);
    damaged[name] = 'D';
    CHECK_THAT(error_of(damaged), Catch::Contains("data section CRC mismatch"));
    CHECK_THAT(error_of(damaged, {.ignore_summary = true}),
               Catch::Contains("data section CRC mismatch"));
    // Told not to check it, the reader takes the Schema from the summary and reads the file.
    CHECK(error_of(damaged, {.check_data_crc = false}).empty());
  }
  SECTION("a chunk larger than the reader accepts") {
    CHECK_THAT(error_of(bytes, {.max_chunk_bytes = 500}),
               Catch::Contains("exceeds the reader's limit of 500"));
  }
  SECTION("a missing file") {
    Result<std::unique_ptr<McapReader>> r = McapReader::open(dir / "none.mcap");
    REQUIRE_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Catch::Contains("none.mcap"));
  }
}

TEST_CASE("mcap reader reads files laid out as other writers do", "[record][mcap]") {
  const std::string inner = schema_record(1, "s") + channel_record(3, 1, "/in_chunk") +
                            message_record(3, 10, 200, "{\"in\":1}") +
                            message_record(3, 11, 300, "{\"in\":2}");
  // Messages outside chunks, and a chunk that brings its own Schema and Channel.
  const std::string data = schema_record(2, "t") + channel_record(7, 2, "/outside") +
                           message_record(7, 1, 100, "{\"out\":1}");

  SECTION("uncompressed, with and without Data End") {
    for (const bool data_end : {true, false}) {
      const std::string file = file_of(data + chunk_record(inner, "", inner, crc(inner)) +
                                           message_record(7, 2, 400, "{\"out\":2}"),
                                       data_end);
      Result<std::unique_ptr<McapReader>> r = McapReader::open_bytes(file, "other.mcap");
      REQUIRE(r.is_ok());
      CHECK_FALSE((*r)->has_summary());
      CHECK((*r)->truncation().empty());
      CHECK((*r)->library() == "hand-made");
      CHECK((*r)->channels().size() == 2);
      const std::vector<McapMessage> read = read_all(**r);
      REQUIRE(read.size() == 4);
      CHECK(read[0].data == "{\"out\":1}");
      CHECK_FALSE(read[0].chunk_offset.has_value());
      CHECK(read[1].data == "{\"in\":1}");
      CHECK(read[1].chunk_offset.has_value());
      CHECK(read[2].log_time_ns == 300);
      CHECK(read[3].sequence == 2);
      CHECK((*r)->log_times(3).value() == std::vector<std::uint64_t>{200, 300});
    }
  }
  SECTION("zstd") {
    std::string stored(ZSTD_compressBound(inner.size()), '\0');
    stored.resize(ZSTD_compress(stored.data(), stored.size(), inner.data(), inner.size(), 3));
    Result<std::unique_ptr<McapReader>> r = McapReader::open_bytes(
        file_of(data + chunk_record(inner, "zstd", stored, crc(inner))), "z");
    REQUIRE(r.is_ok());
    const std::vector<McapMessage> read = read_all(**r);
    REQUIRE(read.size() == 3);
    CHECK(read[2].data == "{\"in\":2}");
    SECTION("whose CRC does not match") {
      CHECK_THAT(error_of(file_of(data + chunk_record(inner, "zstd", stored, crc(inner) ^ 1))),
                 Catch::Contains("chunk CRC mismatch"));
    }
    SECTION("cut short") {
      CHECK_THAT(error_of(file_of(data + chunk_record(inner, "zstd", stored.substr(0, 10), 0))),
                 Catch::Contains("zstd chunk does not decompress"));
    }
  }
  SECTION("lz4 frames") {
    std::string stored(LZ4F_compressFrameBound(inner.size(), nullptr), '\0');
    stored.resize(
        LZ4F_compressFrame(stored.data(), stored.size(), inner.data(), inner.size(), nullptr));
    Result<std::unique_ptr<McapReader>> r =
        McapReader::open_bytes(file_of(data + chunk_record(inner, "lz4", stored, crc(inner))), "l");
    REQUIRE(r.is_ok());
    const std::vector<McapMessage> read = read_all(**r);
    REQUIRE(read.size() == 3);
    CHECK(read[1].data == "{\"in\":1}");
    SECTION("that decompress to more than the chunk says") {
      std::string small = inner.substr(0, inner.size() - 5);
      CHECK_THAT(error_of(file_of(data + chunk_record(small, "lz4", stored, 0))),
                 Catch::Contains("more than its uncompressed_size"));
    }
  }
  SECTION("an unknown compression, named") {
    CHECK_THAT(error_of(file_of(data + chunk_record(inner, "bz2", inner, 0))),
               Catch::Contains("compressed with 'bz2'"));
  }
  SECTION("a message before its channel") {
    CHECK_THAT(error_of(file_of(message_record(9, 1, 1, "{}"))),
               Catch::Contains("channel 9, which no earlier Channel record defines"));
  }
  SECTION("a channel redefined differently") {
    CHECK_THAT(error_of(file_of(data + channel_record(7, 2, "/other"))),
               Catch::Contains("differs from an earlier Channel record"));
  }
  SECTION("a record with a field past its end") {
    std::string bad = schema_record(2, "t");
    bad[1] = static_cast<char>(bad[1] - 3);  // the length: 3 bytes fewer than its fields
    CHECK_THAT(error_of(file_of(bad)), Catch::Contains("Schema (0x03) record: field 'data'"));
  }
  SECTION("opcode zero") {
    CHECK_THAT(error_of(file_of(std::string(20, '\0'))), Catch::Contains("opcode 0x00"));
  }
}
