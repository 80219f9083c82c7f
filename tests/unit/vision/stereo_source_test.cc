#include <unistd.h>
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "vision/image_sequence_stereo_source.h"
#include "vision/stereo_source.h"
#include "vision/video_stereo_source.h"

namespace needlepick {
namespace {

std::filesystem::path fresh_dir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("needlepick_vision_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

/// Frame k of a test stream: uniform grey 20 + 20k (so the pairing can be read back through
/// lossy MJPG), plus `offset` for the right eye.
cv::Mat test_image(int k, int offset, cv::Size size = cv::Size(160, 120)) {
  return cv::Mat(size, CV_8UC3, cv::Scalar::all(20 + 20 * k + offset));
}

double grey(const cv::Mat& m) { return cv::mean(m)[0]; }

void write_video(const std::filesystem::path& path, int frames, double fps, int offset,
                 cv::Size size = cv::Size(160, 120)) {
  cv::VideoWriter writer(path.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps, size);
  REQUIRE(writer.isOpened());
  for (int k = 0; k < frames; ++k) writer.write(test_image(k, offset, size));
}

}  // namespace

TEST_CASE("video source pairs two streams frame by frame", "[vision][source]") {
  const auto dir = fresh_dir("video");
  write_video(dir / "left.avi", 10, 25.0, 0);
  write_video(dir / "right.avi", 10, 25.0, 5);
  VideoSourceOptions options;
  options.left = (dir / "left.avi").string();
  options.right = (dir / "right.avi").string();
  StereoSourceConfig config;
  config.kind = "video";
  config.video = options;
  const auto source = make_stereo_source(config);
  for (int k = 0; k < 10; ++k) {
    const Timestamp now = from_seconds(0.04 * k + 100.0);
    auto frame = source->next(now);
    REQUIRE(frame.is_ok());
    CHECK(frame->seq == static_cast<std::uint64_t>(k));
    CHECK(frame->left_index == k);
    CHECK(frame->right_index == k);
    CHECK(frame->capture_stamp == now);
    CHECK(frame->left.size() == cv::Size(160, 120));
    CHECK(grey(frame->left) == Approx(20 + 20 * k).margin(3));
    CHECK(grey(frame->right) == Approx(25 + 20 * k).margin(3));
  }
  CHECK(source->image_size() == cv::Size(160, 120));
  const auto end = source->next(Timestamp{0});
  CHECK(end.status().code() == StatusCode::kUnavailable);
  CHECK(source->exhausted());
  CHECK(source->stats().pairs_delivered == 10);
  CHECK(source->stats().unpaired == 0);
}

TEST_CASE("video source reports frames of one stream that have no partner", "[vision][source]") {
  const auto dir = fresh_dir("video_short");
  write_video(dir / "left.avi", 8, 25.0, 0);
  write_video(dir / "right.avi", 5, 25.0, 0);
  VideoStereoSource source(
      {"two_streams", (dir / "left.avi").string(), (dir / "right.avi").string(), 0.02, 0, 0});
  int pairs = 0, stale = 0;
  for (int i = 0; i < 20 && !source.exhausted(); ++i) {
    const auto frame = source.next(Timestamp{0});
    if (frame.is_ok()) {
      ++pairs;
      CHECK(grey(frame->left) == Approx(grey(frame->right)).margin(3));
    } else if (frame.status().code() == StatusCode::kStale) {
      ++stale;
    }
  }
  CHECK(pairs == 5);
  CHECK(stale == 3);
  CHECK(source.stats().unpaired == 3);
  CHECK(source.exhausted());
}

TEST_CASE("video source refuses to pair streams whose timestamps drift apart", "[vision][source]") {
  const auto dir = fresh_dir("video_skew");
  write_video(dir / "left.avi", 6, 25.0, 0);
  write_video(dir / "right.avi", 6, 12.5, 0);  // same indices, twice the time per frame
  VideoStereoSource source(
      {"two_streams", (dir / "left.avi").string(), (dir / "right.avi").string(), 0.02, 0, 0});
  int pairs = 0;
  while (!source.exhausted()) {
    const auto frame = source.next(Timestamp{0});
    if (!frame.is_ok()) continue;
    ++pairs;
    const Duration skew = frame->left_source_stamp - frame->right_source_stamp;
    CHECK(std::abs(to_seconds(skew)) <= 0.02);
  }
  CHECK(pairs == 1);  // only frame 0 (both at t = 0)
  CHECK(source.stats().out_of_sync == 5);
}

TEST_CASE("video source splits a side-by-side stream", "[vision][source]") {
  const auto dir = fresh_dir("video_sbs");
  {
    cv::VideoWriter writer((dir / "sbs.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
                           25.0, cv::Size(320, 120));
    REQUIRE(writer.isOpened());
    for (int k = 0; k < 4; ++k) {
      cv::Mat frame(120, 320, CV_8UC3);
      test_image(k, 0).copyTo(frame(cv::Rect(0, 0, 160, 120)));
      test_image(k, 100).copyTo(frame(cv::Rect(160, 0, 160, 120)));
      writer.write(frame);
    }
  }
  VideoSourceOptions options;
  options.layout = "side_by_side";
  options.left = (dir / "sbs.avi").string();
  options.width_px = 160;
  options.height_px = 120;
  VideoStereoSource source(options);
  for (int k = 0; k < 4; ++k) {
    const auto frame = source.next(Timestamp{0});
    REQUIRE(frame.is_ok());
    CHECK(frame->left.size() == cv::Size(160, 120));
    CHECK(grey(frame->left(cv::Rect(8, 8, 144, 104))) == Approx(20 + 20 * k).margin(3));
    CHECK(grey(frame->right(cv::Rect(8, 8, 144, 104))) == Approx(120 + 20 * k).margin(3));
  }
  CHECK(source.next(Timestamp{0}).status().code() == StatusCode::kUnavailable);

  // A stream that is not the expected size is refused when it is opened, naming it.
  VideoSourceOptions wrong = options;
  wrong.width_px = 640;
  CHECK_THROWS_WITH(VideoStereoSource(wrong),
                    Catch::Contains("side-by-side stream") &&
                        Catch::Contains("is 160x120 per eye, expected 640x120"));
}

TEST_CASE("video source paces a file at its own frame rate and names a wrong-sized eye",
          "[vision][source]") {
  const auto dir = fresh_dir("video_rate");
  write_video(dir / "left.avi", 3, 12.5, 0);
  write_video(dir / "right.avi", 3, 12.5, 0);
  VideoSourceOptions options;
  options.left = (dir / "left.avi").string();
  options.right = (dir / "right.avi").string();
  const VideoStereoSource source(options);
  REQUIRE(source.frame_period().has_value());
  CHECK(to_seconds(*source.frame_period()) == Approx(0.08).epsilon(0.01));
  options.frame_rate_hz = 50.0;
  CHECK(to_seconds(*VideoStereoSource(options).frame_period()) == Approx(0.02));
  options.width_px = 320;
  options.height_px = 240;
  CHECK_THROWS_WITH(VideoStereoSource(options),
                    Catch::Contains("left stream") && Catch::Contains("expected 320x240"));
}

TEST_CASE("image globs are paired by sorted name and checked on the first pair",
          "[vision][source]") {
  const auto dir = fresh_dir("image_globs");
  std::filesystem::create_directories(dir / "L");
  std::filesystem::create_directories(dir / "R");
  // Names that sort by position, not by a number in a pattern; the right eye has one fewer.
  const std::vector<std::string> names = {"a_first.png", "b_second.png", "c_third.png"};
  for (std::size_t k = 0; k < names.size(); ++k) {
    cv::imwrite((dir / "L" / names[k]).string(), test_image(static_cast<int>(k), 0));
    if (k < 2) cv::imwrite((dir / "R" / names[k]).string(), test_image(static_cast<int>(k), 1));
  }
  std::ofstream(dir / "L" / "z_notes.txt") << "not an image";  // matches no *.png
  ImageSequenceOptions options;
  options.left_glob = (dir / "L" / "*.png").string();
  options.right_glob = (dir / "R" / "*.png").string();
  options.frame_rate_hz = 10.0;
  ImageSequenceStereoSource source(options);
  CHECK(source.size() == 3);
  CHECK(source.image_size() == test_image(0, 0).size());
  REQUIRE(source.frame_period().has_value());
  CHECK(to_seconds(*source.frame_period()) == Approx(0.1));
  for (int k = 0; k < 2; ++k) {
    const auto frame = source.next(Timestamp{0});
    REQUIRE(frame.is_ok());
    CHECK(frame->left_index == k);
    CHECK(grey(frame->left) == Approx(20.0 + 20.0 * k));
    CHECK(grey(frame->right) == Approx(21.0 + 20.0 * k));
    CHECK(to_seconds(frame->left_source_stamp) == Approx(0.1 * k));
  }
  const auto unpaired = source.next(Timestamp{0});
  CHECK(unpaired.status().code() == StatusCode::kStale);
  CHECK_THAT(unpaired.status().message(), Catch::Contains("the right image is missing"));
  CHECK(source.exhausted());

  ImageSequenceOptions none = options;
  none.right_glob = (dir / "R" / "*.jpg").string();
  CHECK_THROWS_WITH(ImageSequenceStereoSource(none),
                    Catch::Contains("no file matches the right glob"));
  ImageSequenceOptions sized = options;
  sized.width_px = 640;
  sized.height_px = 480;
  CHECK_THROWS_WITH(ImageSequenceStereoSource(sized),
                    Catch::Contains("the left image") && Catch::Contains("expected 640x480"));
}

TEST_CASE("video source names a stream it cannot open", "[vision][source]") {
  VideoSourceOptions options;
  options.left = "/nonexistent/left.avi";
  options.right = "/nonexistent/right.avi";
  CHECK_THROWS_WITH(VideoStereoSource(options), Catch::Contains("left"));
}

TEST_CASE("image sequence source pairs by index and reports a missing image", "[vision][source]") {
  const auto dir = fresh_dir("images");
  for (int k = 0; k < 6; ++k) {
    cv::imwrite((dir / format_sequence_name("left_%06d.png", k)).string(), test_image(k, 0));
    if (k != 3) {
      cv::imwrite((dir / format_sequence_name("right_%06d.png", k)).string(), test_image(k, 1));
    }
  }
  cv::imwrite((dir / "left_000009.png").string(), test_image(9, 0));  // no right partner
  std::ofstream(dir / "notes.txt") << "not an image";                 // ignored: matches no pattern
  ImageSequenceOptions options;
  options.directory = dir;
  StereoSourceConfig config;
  config.kind = "image_sequence";
  config.image_sequence = options;
  const auto source = make_stereo_source(config);

  std::vector<std::int64_t> delivered;
  std::vector<std::string> problems;
  while (!source->exhausted()) {
    const auto frame = source->next(Timestamp{0});
    if (frame.is_ok()) {
      delivered.push_back(frame->left_index);
      CHECK(frame->left_index == frame->right_index);
      CHECK(grey(frame->left) == Approx(static_cast<double>(20 + 20 * frame->left_index)));
      CHECK(grey(frame->right) == Approx(static_cast<double>(21 + 20 * frame->left_index)));
      CHECK(frame->left_source_stamp ==
            from_seconds(static_cast<double>(frame->left_index) / 25.0));
    } else {
      CHECK(frame.status().code() == StatusCode::kStale);
      problems.push_back(frame.status().message());
    }
  }
  CHECK(delivered == std::vector<std::int64_t>{0, 1, 2, 4, 5});
  REQUIRE(problems.size() == 2);
  CHECK_THAT(problems[0], Catch::Contains("right_000003.png"));
  CHECK_THAT(problems[1], Catch::Contains("right_000009.png"));
  CHECK(source->stats().unpaired == 2);
  CHECK(source->stats().pairs_delivered == 5);
  CHECK(source->next(Timestamp{0}).status().code() == StatusCode::kUnavailable);
}

TEST_CASE("image sequence names and patterns", "[vision][source]") {
  CHECK(format_sequence_name("left_%06d.png", 123) == "left_000123.png");
  CHECK(format_sequence_name("img%d.jpg", 7) == "img7.jpg");
  CHECK(parse_sequence_name("left_%06d.png", "left_000123.png") == 123);
  CHECK_FALSE(parse_sequence_name("left_%06d.png", "right_000123.png").has_value());
  CHECK_FALSE(parse_sequence_name("left_%06d.png", "left_12a.png").has_value());
  CHECK_THROWS_AS(format_sequence_name("left.png", 1), std::invalid_argument);
  CHECK_THROWS_AS(format_sequence_name("left_%s.png", 1), std::invalid_argument);
  ImageSequenceOptions options;
  options.directory = fresh_dir("images_empty");
  CHECK_THROWS_AS(ImageSequenceStereoSource(options), std::runtime_error);
}

TEST_CASE("source factory builds registered kinds and rejects unknown ones", "[vision][source]") {
  StereoSourceConfig config;
  config.kind = "synthetic";
  CHECK_THROWS_AS(make_stereo_source(config), std::invalid_argument);
  bool called = false;
  StereoSourceMakers makers;
  makers["synthetic"] = [&](const StereoSourceConfig&) -> std::unique_ptr<StereoSource> {
    called = true;
    return nullptr;
  };
  make_stereo_source(config, makers);
  CHECK(called);
}

}  // namespace needlepick
