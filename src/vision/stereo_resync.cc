#include "vision/stereo_resync.h"

#include <algorithm>
#include <stdexcept>

namespace needlepick {
void validate(const StereoResyncConfig& c) {
  if (c.history < 1 || c.history > 64) {
    throw std::invalid_argument("stereo_resync.history must be in [1, 64]");
  }
  if (!(c.tolerance_s >= 0.0 && c.tolerance_s <= 1.0)) {
    throw std::invalid_argument("stereo_resync.tolerance_s must be in [0, 1] s");
  }
}

StereoResync::StereoResync(const StereoResyncConfig& config) : config_(config) {
  validate(config_);
}

void StereoResync::reset() {
  left_.clear();
  right_.clear();
  last_delivered_.reset();
}

void StereoResync::remember(std::deque<EyeImage>& history, const cv::Mat& image, Timestamp stamp,
                            std::int64_t index, std::size_t limit) {
  if (!history.empty() && history.back().stamp == stamp) return;  // the same image again
  EyeImage e;
  // Reuse the oldest buffer when full (no allocation in the steady state).
  if (history.size() >= limit) {
    e.image = std::move(history.front().image);
    history.pop_front();
  }
  image.copyTo(e.image);
  e.stamp = stamp;
  e.index = index;
  history.push_back(std::move(e));
}

std::optional<StereoFrame> StereoResync::push(const StereoFrame& frame) {
  const Duration tolerance = from_seconds(config_.tolerance_s);
  const bool in_sync =
      abs_difference(frame.left_source_stamp, frame.right_source_stamp) <= tolerance;
  const auto limit = static_cast<std::size_t>(config_.history);
  remember(left_, frame.left, frame.left_source_stamp, frame.left_index, limit);
  remember(right_, frame.right, frame.right_source_stamp, frame.right_index, limit);
  if (in_sync) {
    last_delivered_ = std::max(frame.left_source_stamp, frame.right_source_stamp);
    return frame;
  }
  // The newest left/right images whose stamps agree.
  for (auto l = left_.rbegin(); l != left_.rend(); ++l) {
    for (auto r = right_.rbegin(); r != right_.rend(); ++r) {
      if (abs_difference(l->stamp, r->stamp) > tolerance) continue;
      const Timestamp stamp = std::max(l->stamp, r->stamp);
      if (last_delivered_ && stamp <= *last_delivered_) break;  // nothing newer than delivered
      last_delivered_ = stamp;
      const Timestamp newest = std::max(frame.left_source_stamp, frame.right_source_stamp);
      StereoFrame out;
      // Copies: the history buffers are reused by later pushes.
      out.left = l->image.clone();
      out.right = r->image.clone();
      out.capture_stamp = frame.capture_stamp - (newest - stamp);
      out.seq = frame.seq;
      out.left_source_stamp = l->stamp;
      out.right_source_stamp = r->stamp;
      out.left_index = l->index;
      out.right_index = r->index;
      ++repaired_;
      return out;
    }
  }
  ++unmatched_;
  return std::nullopt;
}

}  // namespace needlepick
