#include "vision/frame_check.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

namespace needlepick {

void validate(const FrameCheckConfig& c) {
  if (c.max_identical_frames < 0 || c.max_identical_frames > 1000) {
    throw std::invalid_argument("frame_check.max_identical_frames must be in [0, 1000]");
  }
  if (c.sampled_rows < 1 || c.sampled_rows > 4096) {
    throw std::invalid_argument("frame_check.sampled_rows must be in [1, 4096]");
  }
  if (!(c.max_stereo_skew_s >= 0.0 && c.max_stereo_skew_s <= 10.0)) {
    throw std::invalid_argument("frame_check.max_stereo_skew_s must be in [0, 10] s");
  }
}

FrameCheck::FrameCheck(const FrameCheckConfig& config) : config_(config) { validate(config_); }

void FrameCheck::reset() {
  have_previous_ = false;
  identical_run_ = 0;
}

void FrameCheck::sample(const StereoFrame& frame, std::vector<unsigned char>& out) const {
  out.clear();
  for (const cv::Mat* image : {&frame.left, &frame.right}) {
    const int rows = image->rows;
    const std::size_t row_bytes = static_cast<std::size_t>(image->cols) * image->elemSize();
    const int n = std::min(config_.sampled_rows, rows);
    for (int k = 0; k < n; ++k) {
      // Evenly spaced rows, away from the edges.
      const int r = static_cast<int>((static_cast<long long>(2 * k + 1) * rows) / (2 * n));
      const unsigned char* p = image->ptr<unsigned char>(r);
      out.insert(out.end(), p, p + row_bytes);
    }
  }
}

Status FrameCheck::check(const StereoFrame& frame) {
  const Duration skew = abs_difference(frame.left_source_stamp, frame.right_source_stamp);
  if (to_seconds(skew) > config_.max_stereo_skew_s) {
    ++skewed_frames_;
    return Status(StatusCode::kInvalidArgument,
                  "frame " + std::to_string(frame.seq) + ": left/right out of sync by " +
                      std::to_string(to_seconds(skew) * 1e3) + " ms (tolerance " +
                      std::to_string(config_.max_stereo_skew_s * 1e3) + " ms)");
  }
  if (config_.max_identical_frames == 0 || frame.left.empty() || frame.right.empty()) {
    return Status::ok();
  }
  sample(frame, current_);
  const bool identical = have_previous_ && current_.size() == previous_.size() &&
                         std::memcmp(current_.data(), previous_.data(), current_.size()) == 0;
  current_.swap(previous_);
  have_previous_ = true;
  identical_run_ = identical ? identical_run_ + 1 : 0;
  if (identical_run_ >= config_.max_identical_frames) {
    ++frozen_frames_;
    return Status(StatusCode::kUnavailable,
                  "frame " + std::to_string(frame.seq) + ": camera frozen (" +
                      std::to_string(identical_run_ + 1) + " identical frames in a row)");
  }
  return Status::ok();
}

}  // namespace needlepick
