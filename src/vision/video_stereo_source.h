// Stereo pairs from cv::VideoCapture: two files/devices, or one side-by-side stream.
#pragma once

#include <opencv2/videoio.hpp>

#include "vision/stereo_source.h"

namespace needlepick {

class VideoStereoSource final : public StereoSource {
 public:
  /// Opens the stream(s); throws std::runtime_error naming the one that fails.
  explicit VideoStereoSource(const VideoSourceOptions& options);

  Result<StereoFrame> next(Timestamp now) override;
  bool exhausted() const override { return exhausted_; }
  cv::Size image_size() const override { return size_; }
  const StereoSourceStats& stats() const override { return stats_; }
  /// A file is paced at its container's rate (or frame_rate_hz); devices and pipelines block.
  std::optional<Duration> frame_period() const override { return period_; }

 private:
  Result<StereoFrame> next_two_streams(Timestamp now);
  Result<StereoFrame> next_side_by_side(Timestamp now);
  Status check_size(const cv::Mat& image, const char* eye);
  Result<StereoFrame> finish(StereoFrame frame, Timestamp now);

  VideoSourceOptions options_;
  bool side_by_side_ = false;
  cv::VideoCapture left_;
  cv::VideoCapture right_;
  cv::Mat left_raw_;
  cv::Mat right_raw_;
  cv::Size size_;
  std::optional<Duration> period_;
  bool exhausted_ = false;
  std::int64_t left_count_ = 0;
  std::int64_t right_count_ = 0;
  std::uint64_t next_seq_ = 0;
  StereoSourceStats stats_;
};

}  // namespace needlepick
