// The checks perception applies to each pair (frozen camera, out-of-sync eyes) and the stereo
// re-pairing by stamps.
#include <catch2/catch.hpp>
#include <opencv2/core.hpp>

#include "synthetic_scene.h"
#include "vision/frame_check.h"
#include "vision/stereo_resync.h"

namespace needlepick {
namespace {

cv::Mat noise_image(int seed) {
  cv::Mat m(48, 64, CV_8UC3);
  cv::RNG rng(static_cast<std::uint64_t>(seed) + 1);
  rng.fill(m, cv::RNG::UNIFORM, 0, 255);
  return m;
}

StereoFrame frame_at(const cv::Mat& left, const cv::Mat& right, std::uint64_t seq, double t_s,
                     double right_t_s) {
  StereoFrame f = test::make_frame(left, right, seq, from_seconds(t_s));
  f.left_source_stamp = from_seconds(t_s);
  f.right_source_stamp = from_seconds(right_t_s);
  f.left_index = static_cast<std::int64_t>(seq);
  f.right_index = static_cast<std::int64_t>(std::lround(right_t_s / 0.04));
  return f;
}

}  // namespace

TEST_CASE("frame check: changing frames pass, a frozen camera is refused until it moves again",
          "[vision][frame_check]") {
  FrameCheck check;
  for (int i = 0; i < 5; ++i) {
    const cv::Mat l = noise_image(2 * i), r = noise_image(2 * i + 1);
    CHECK(check.check(frame_at(l, r, static_cast<std::uint64_t>(i), 0.04 * i, 0.04 * i)).is_ok());
  }
  const cv::Mat l = noise_image(100), r = noise_image(101);
  CHECK(check.check(frame_at(l, r, 5, 0.20, 0.20)).is_ok());
  // The same images again with fresh stamps (a driver stuck on one buffer): refused.
  for (int i = 6; i < 10; ++i) {
    const Status s = check.check(
        frame_at(l.clone(), r.clone(), static_cast<std::uint64_t>(i), 0.04 * i, 0.04 * i));
    CHECK(s.code() == StatusCode::kUnavailable);
    CHECK(s.message().find("frozen") != std::string::npos);
  }
  CHECK(check.frozen_frames() == 4);
  // One changed pixel in one sampled row of one eye is a new frame.
  cv::Mat l2 = l.clone();
  l2.at<cv::Vec3b>(l2.rows / 32, 3)[0] ^= 1;
  CHECK(check.check(frame_at(l2, r, 10, 0.40, 0.40)).is_ok());
  CHECK(check.identical_run() == 0);
}

TEST_CASE("frame check: off means identical frames pass, and bad settings are named",
          "[vision][frame_check]") {
  FrameCheckConfig c;
  c.max_identical_frames = 0;
  FrameCheck check(c);
  const cv::Mat l = noise_image(1), r = noise_image(2);
  for (int i = 0; i < 4; ++i) {
    CHECK(check.check(frame_at(l, r, static_cast<std::uint64_t>(i), 0.04 * i, 0.04 * i)).is_ok());
  }
  FrameCheckConfig bad;
  bad.sampled_rows = 0;
  CHECK_THROWS_WITH(FrameCheck(bad), Catch::Contains("sampled_rows"));
  bad = {};
  bad.max_stereo_skew_s = -1.0;
  CHECK_THROWS_WITH(FrameCheck(bad), Catch::Contains("max_stereo_skew_s"));
}

TEST_CASE("frame check: eyes captured at different times are refused", "[vision][frame_check]") {
  FrameCheck check;
  const Status s = check.check(frame_at(noise_image(1), noise_image(2), 0, 1.0, 0.92));
  CHECK(s.code() == StatusCode::kInvalidArgument);
  CHECK(s.message().find("out of sync") != std::string::npos);
  CHECK(check.check(frame_at(noise_image(3), noise_image(4), 1, 1.04, 1.05)).is_ok());
  CHECK(check.skewed_frames() == 1);
}

TEST_CASE("stereo resync: in-sync pairs pass through, a lagging eye is re-paired by stamp",
          "[vision][resync]") {
  StereoResync resync;
  std::vector<cv::Mat> left, right;
  for (int i = 0; i < 12; ++i) {
    left.push_back(noise_image(2 * i));
    right.push_back(noise_image(2 * i + 1));
  }
  // In sync: the same frame back.
  for (int i = 0; i < 4; ++i) {
    const auto out =
        resync.push(frame_at(left[static_cast<std::size_t>(i)], right[static_cast<std::size_t>(i)],
                             static_cast<std::uint64_t>(i), 0.04 * i, 0.04 * i));
    REQUIRE(out);
    CHECK(out->left.data == left[static_cast<std::size_t>(i)].data);
  }
  // The right eye now lags two frames: right image i-2 arrives with left image i.
  int delivered = 0;
  for (int i = 4; i < 12; ++i) {
    const auto li = static_cast<std::size_t>(i), ri = static_cast<std::size_t>(i - 2);
    const auto out = resync.push(
        frame_at(left[li], right[ri], static_cast<std::uint64_t>(i), 0.04 * i, 0.04 * (i - 2)));
    if (!out) continue;
    ++delivered;
    // The pair delivered has matching stamps and both images from that instant.
    CHECK(out->left_source_stamp == out->right_source_stamp);
    const auto k = static_cast<std::size_t>(std::lround(to_seconds(out->left_source_stamp) / 0.04));
    CHECK(cv::norm(out->left, left[k], cv::NORM_INF) == 0.0);
    CHECK(cv::norm(out->right, right[k], cv::NORM_INF) == 0.0);
    // Its capture stamp is moved back by the lag.
    CHECK(to_seconds(out->capture_stamp) == Approx(0.04 * (i - 2)).margin(1e-9));
  }
  // While the lag begins, frames 2 and 3 were already delivered: nothing is delivered twice,
  // so the first two lagging frames give nothing; every later one gives a pair.
  CHECK(delivered == 6);
  CHECK(resync.repaired() == 6);
  CHECK(resync.unmatched() == 2);
}

}  // namespace needlepick
