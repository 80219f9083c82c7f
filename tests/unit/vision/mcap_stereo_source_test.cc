// The mcap camera source on recordings written here with record::McapWriter, laid out as
// `needlepick run --record` writes them: foxglove.CompressedImage JSON on /camera/left/image and
// /camera/right/image, both eyes of a frame stamped with its capture time.
#include "vision/mcap_stereo_source.h"

#include <unistd.h>

#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "record/mcap_writer.h"
#include "support/temp_dir.h"

using namespace needlepick;

using needlepick::testing::read_bytes;
using needlepick::testing::TempDir;

namespace {

std::string base64(const std::vector<unsigned char>& bytes) {
  static const char* const kAlphabet =
      "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const std::uint32_t n = (std::uint32_t{bytes[i]} << 16) |
                            (i + 1 < bytes.size() ? std::uint32_t{bytes[i + 1]} << 8 : 0) |
                            (i + 2 < bytes.size() ? std::uint32_t{bytes[i + 2]} : 0);
    out += kAlphabet[(n >> 18) & 63];
    out += kAlphabet[(n >> 12) & 63];
    out += i + 1 < bytes.size() ? kAlphabet[(n >> 6) & 63] : '=';
    out += i + 2 < bytes.size() ? kAlphabet[n & 63] : '=';
  }
  return out;
}

/// A PNG (lossless) image whose every pixel is (value, 255 - value, eye), as CompressedImage JSON.
std::string image_json(int value, int eye, cv::Size size = {32, 24}) {
  const cv::Mat image(size, CV_8UC3, cv::Scalar(value, 255 - value, eye));
  std::vector<unsigned char> png;
  REQUIRE(cv::imencode(".png", image, png));
  return nlohmann::json{{"timestamp", {{"sec", 0}, {"nsec", 0}}},
                        {"frame_id", eye == 0 ? "E" : "F"},
                        {"format", "png"},
                        {"data", base64(png)}}
      .dump();
}

constexpr std::uint64_t kT0 = 1'700'000'000'000'000'000ULL;
constexpr std::uint64_t kFrameNs = 200'000'000ULL;  // 5 Hz, as `run` records the camera

/// One image message: `eye` 0 left, 1 right, at `t_ns`, showing `value`.
struct Shot {
  int eye;
  std::uint64_t t_ns;
  int value;
};

std::filesystem::path write_recording(const TempDir& dir, const std::vector<Shot>& shots,
                                      const std::string& name = "rec.mcap",
                                      cv::Size size = {32, 24}) {
  const auto path = dir / name;
  record::McapWriter writer;
  REQUIRE(writer.open(path));
  const std::uint16_t schema =
      writer.add_schema("foxglove.CompressedImage", "jsonschema", "{}").value();
  const std::uint16_t other = writer.add_channel(0, "/robot/joints", "json").value();
  const std::uint16_t left = writer.add_channel(schema, "/camera/left/image", "json").value();
  const std::uint16_t right = writer.add_channel(schema, "/camera/right/image", "json").value();
  std::uint32_t seq = 0;
  for (const Shot& s : shots) {
    REQUIRE(writer.write_message(other, seq++, s.t_ns, s.t_ns, "{\"joints\":[]}"));
    REQUIRE(writer.write_message(s.eye == 0 ? left : right, seq++, s.t_ns, s.t_ns,
                                 image_json(s.value, s.eye, size)));
  }
  REQUIRE(writer.close());
  return path;
}

/// `frames` frames, both eyes each, 5 Hz.
std::vector<Shot> frames(int count) {
  std::vector<Shot> shots;
  for (int i = 0; i < count; ++i) {
    shots.push_back({0, kT0 + i * kFrameNs, 10 * i});
    shots.push_back({1, kT0 + i * kFrameNs, 10 * i});
  }
  return shots;
}

/// The pixel image_json draws.
cv::Vec3b pixel(int value, int eye) {
  return {static_cast<unsigned char>(value), static_cast<unsigned char>(255 - value),
          static_cast<unsigned char>(eye)};
}

McapSourceOptions options_for(const std::filesystem::path& path) {
  McapSourceOptions o;
  o.file = path;
  return o;
}

}  // namespace

TEST_CASE("mcap source pairs the eyes by log time and stamps them from the recording",
          "[vision][source][mcap]") {
  TempDir dir("mcap_source_test");
  McapStereoSource source(options_for(write_recording(dir, frames(5))));
  CHECK(source.image_size() == cv::Size(32, 24));
  CHECK(source.left_images() == 5);
  CHECK(source.right_images() == 5);
  CHECK(source.indexed());
  for (int i = 0; i < 5; ++i) {
    Result<StereoFrame> f = source.next(Timestamp{123});
    REQUIRE(f.is_ok());
    CHECK(f->seq == static_cast<std::uint64_t>(i));
    CHECK(f->left_index == i);
    CHECK(f->right_index == i);
    CHECK(f->capture_stamp == Timestamp{123});
    CHECK(f->left_source_stamp.count() == static_cast<std::int64_t>(kT0 + i * kFrameNs));
    CHECK(f->right_source_stamp == f->left_source_stamp);
    REQUIRE(f->left.type() == CV_8UC3);
    CHECK(f->left.at<cv::Vec3b>(3, 4) == pixel(10 * i, 0));
    CHECK(f->right.at<cv::Vec3b>(3, 4) == pixel(10 * i, 1));
  }
  CHECK_FALSE(source.exhausted());
  Result<StereoFrame> end = source.next(Timestamp{0});
  REQUIRE_FALSE(end.is_ok());
  CHECK(end.status().code() == StatusCode::kUnavailable);
  CHECK(source.exhausted());
  CHECK(source.stats().pairs_delivered == 5);
  CHECK(source.stats().unpaired == 0);
  CHECK(source.stats().out_of_sync == 0);
  CHECK(source.next(Timestamp{0}).status().code() == StatusCode::kUnavailable);
}

TEST_CASE("mcap source refuses unpaired and out-of-sync images and counts them",
          "[vision][source][mcap]") {
  TempDir dir("mcap_source_test");
  const std::uint64_t skewed = 50'000'000ULL;  // 50 ms: beyond the 20 ms tolerance
  const std::vector<Shot> shots = {{0, kT0, 0},
                                   {1, kT0, 0},             // pair 0
                                   {0, kT0 + kFrameNs, 1},  // right missing
                                   {0, kT0 + 2 * kFrameNs, 2},
                                   {1, kT0 + 2 * kFrameNs, 2},  // pair 1
                                   {1, kT0 + 3 * kFrameNs, 3},  // left missing...
                                   {0, kT0 + 4 * kFrameNs, 4},
                                   {1, kT0 + 4 * kFrameNs, 4},  // ...pair 2 after it
                                   {0, kT0 + 5 * kFrameNs, 5},
                                   {1, kT0 + 5 * kFrameNs + skewed, 5},  // out of sync
                                   {0, kT0 + 6 * kFrameNs, 6},
                                   {1, kT0 + 6 * kFrameNs + 5'000'000, 6},  // 5 ms: pair 3
                                   {1, kT0 + 7 * kFrameNs, 7},
                                   {0, kT0 + 7 * kFrameNs, 7},   // right first: pair 4
                                   {0, kT0 + 8 * kFrameNs, 8}};  // left at the end
  McapStereoSource source(options_for(write_recording(dir, shots)));
  std::vector<int> delivered;
  std::vector<std::string> refusals;
  while (!source.exhausted()) {
    Result<StereoFrame> f = source.next(Timestamp{0});
    if (f.is_ok()) {
      CHECK(f->left.at<cv::Vec3b>(0, 0)[0] == f->right.at<cv::Vec3b>(0, 0)[0]);
      delivered.push_back(f->left.at<cv::Vec3b>(0, 0)[0]);
    } else if (f.status().code() == StatusCode::kStale) {
      refusals.push_back(f.status().message());
    }
  }
  CHECK(delivered == std::vector<int>{0, 2, 4, 6, 7});
  CHECK(source.stats().pairs_delivered == 5);
  CHECK(source.stats().unpaired == 3);
  CHECK(source.stats().out_of_sync == 1);
  REQUIRE(refusals.size() == 4);
  CHECK_THAT(refusals[0], Catch::Contains("left image 1") && Catch::Contains("no right image"));
  CHECK_THAT(refusals[1], Catch::Contains("right image 2") && Catch::Contains("no left image"));
  CHECK_THAT(refusals[2], Catch::Contains("0.050000 s apart"));
  CHECK_THAT(refusals[3], Catch::Contains("left image 7"));
}

TEST_CASE("mcap source paces at the recording's frame spacing or as fast as it is read",
          "[vision][source][mcap]") {
  TempDir dir("mcap_source_test");
  std::vector<Shot> shots = frames(6);
  // A pause of 2 s after the third frame: the median spacing is still 0.2 s.
  for (std::size_t i = 6; i < shots.size(); ++i) shots[i].t_ns += 2'000'000'000ULL;
  const auto path = write_recording(dir, shots);
  McapSourceOptions o = options_for(path);
  {
    McapStereoSource recorded(o);
    REQUIRE(recorded.frame_period().has_value());
    CHECK(recorded.frame_period()->count() == static_cast<std::int64_t>(kFrameNs));
    CHECK_FALSE(recorded.paced_by_consumer());
  }
  o.speed = "full";
  McapStereoSource full(o);
  CHECK_FALSE(full.frame_period().has_value());
  CHECK(full.paced_by_consumer());
  int pairs = 0;
  while (full.next(Timestamp{0}).is_ok()) ++pairs;
  CHECK(pairs == 6);
  CHECK(full.exhausted());

  o.speed = "fast";
  CHECK_THROWS_WITH(McapStereoSource(o), Catch::Contains("speed must be recorded or full"));
}

TEST_CASE("mcap source names what is wrong with a recording", "[vision][source][mcap]") {
  TempDir dir("mcap_source_test");
  SECTION("no such file") {
    CHECK_THROWS_WITH(McapStereoSource(options_for(dir / "none.mcap")),
                      Catch::Contains("none.mcap"));
  }
  SECTION("not an MCAP file") {
    const auto path = dir / "text.mcap";
    std::ofstream(path) << "hello";
    CHECK_THROWS_WITH(McapStereoSource(options_for(path)), Catch::Contains("not an MCAP file"));
  }
  SECTION("a channel missing") {
    McapSourceOptions o = options_for(write_recording(dir, frames(2)));
    o.right_topic = "/camera/middle/image";
    CHECK_THROWS_WITH(McapStereoSource(o), Catch::Contains("has no channel /camera/middle/image") &&
                                               Catch::Contains("/camera/left/image"));
  }
  SECTION("a channel whose messages are not images") {
    McapSourceOptions o = options_for(write_recording(dir, frames(2)));
    o.right_topic = "/robot/joints";
    // /robot/joints has no schema (id 0) but messages that are not images: the first one is
    // refused when decoded.
    CHECK_THROWS_WITH(McapStereoSource(o), Catch::Contains("has no string field 'data'"));
  }
  SECTION("no image on a channel") {
    std::vector<Shot> lefts = {{0, kT0, 0}, {0, kT0 + kFrameNs, 1}};
    CHECK_THROWS_WITH(McapStereoSource(options_for(write_recording(dir, lefts))),
                      Catch::Contains("no image on /camera/right/image"));
  }
  SECTION("images of another size than expected") {
    McapSourceOptions o = options_for(write_recording(dir, frames(2), "small.mcap", {16, 12}));
    o.width_px = 32;
    o.height_px = 24;
    CHECK_THROWS_WITH(McapStereoSource(o),
                      Catch::Contains("has 16x12 images on /camera/left/image, expected 32x24"));
  }
}
