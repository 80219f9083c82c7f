// `needlepick render` (src/app/render_command.h): the files it writes read back as a camera
// would read them, and its ground truth agrees with what the images show.
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/videoio.hpp>
#include <string>
#include <vector>

#include "app/cli.h"
#include "app/render_command.h"

using namespace needlepick;

namespace {

std::filesystem::path fresh_dir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("needlepick_render_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  return dir;
}

std::vector<nlohmann::json> read_lines(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::vector<nlohmann::json> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
  return lines;
}

std::vector<cv::Mat> read_video(const std::filesystem::path& path) {
  cv::VideoCapture capture(path.string());
  std::vector<cv::Mat> frames;
  for (cv::Mat f; capture.read(f);) frames.push_back(f.clone());
  return frames;
}

std::string error_code_of(const app::RenderOptions& options) {
  try {
    (void)app::render_recording(options);
  } catch (const app::CliError& e) {
    return e.code();
  }
  return "";
}

}  // namespace

TEST_CASE("render: a still recording reads back with one pose that the images show",
          "[app][render]") {
  app::RenderOptions options;
  options.out_dir = fresh_dir("still");
  options.frames = 4;
  options.still = true;
  options.resolution = {320, 240};
  const nlohmann::json info = app::render_recording(options);
  CHECK(info["frames"] == 4);
  CHECK(info["resolution"] == nlohmann::json({320, 240}));
  CHECK(info["camera"]["fx_px"].get<double>() == Approx(250.0));  // 500 px at 640 wide

  const std::vector<cv::Mat> left = read_video(options.out_dir / "left.avi");
  const std::vector<cv::Mat> right = read_video(options.out_dir / "right.avi");
  REQUIRE(left.size() == 4);
  REQUIRE(right.size() == 4);
  CHECK(left[0].size() == cv::Size(320, 240));
  const std::vector<nlohmann::json> truth = read_lines(options.out_dir / "truth.jsonl");
  REQUIRE(truth.size() == 4);
  CHECK(nlohmann::json::parse(std::ifstream(options.out_dir / "render.json")) == info);

  for (std::size_t k = 0; k < truth.size(); ++k) {
    const nlohmann::json& t = truth[k];
    CHECK(t["frame"] == k);
    CHECK(t["needle_still"] == true);
    CHECK(t["X_EN"] == truth[0]["X_EN"]);  // held still, no tremor
    // Every marker centre lies on the needle's circle (26 mm arc, half a circle: r = 26/pi mm).
    for (std::size_t i = 0; i < 3; ++i) {
      double d2 = 0.0;
      for (std::size_t a = 0; a < 3; ++a) {
        const double d = t["markers_E_m"][i][a].get<double>() - t["X_EN"][a][3].get<double>();
        d2 += d * d;
      }
      CHECK(std::sqrt(d2) == Approx(0.026 / 3.14159265358979).epsilon(1e-6));
    }
    // What the truth says is at each marker's pixel is marker green in the decoded images.
    for (const auto& [eye, images] : {std::pair{"left", &left}, std::pair{"right", &right}}) {
      for (const nlohmann::json& p : t["eyes"][eye]["markers_px"]) {
        const cv::Vec3b bgr =
            (*images)[k].at<cv::Vec3b>(static_cast<int>(std::lround(p[1].get<double>())),
                                       static_cast<int>(std::lround(p[0].get<double>())));
        INFO(eye << " frame " << k << " at " << p << ": BGR " << bgr);
        CHECK(bgr[1] > bgr[0] + 10);
        CHECK(bgr[1] > bgr[2] + 10);
      }
    }
  }
  std::filesystem::remove_all(options.out_dir);
}

TEST_CASE("render: without --still the assistant's tremor moves the needle", "[app][render]") {
  app::RenderOptions options;
  options.out_dir = fresh_dir("moving");
  options.frames = 3;
  options.resolution = {320, 240};
  (void)app::render_recording(options);
  const std::vector<nlohmann::json> truth = read_lines(options.out_dir / "truth.jsonl");
  REQUIRE(truth.size() == 3);
  CHECK(truth[0]["X_EN"] != truth[2]["X_EN"]);
  std::filesystem::remove_all(options.out_dir);
}

TEST_CASE("render: bad options and unwritable places name what is wrong", "[app][render]") {
  app::RenderOptions options;
  options.out_dir = fresh_dir("bad");
  options.frames = 0;
  CHECK(error_code_of(options) == "usage");
  options.frames = 2;
  options.resolution = {100, 100};
  CHECK(error_code_of(options) == "usage");
  options.resolution = {320, 240};
  options.quality = 0;
  CHECK(error_code_of(options) == "usage");
  options.quality = 95;
  // A directory below a regular file cannot be made.
  std::filesystem::create_directories(options.out_dir);
  std::ofstream(options.out_dir / "file") << "x";
  options.out_dir = options.out_dir / "file" / "rec";
  CHECK(error_code_of(options) == "io");
  std::filesystem::remove_all(options.out_dir.parent_path().parent_path());
}
