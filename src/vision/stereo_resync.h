// Re-pairs the eyes of a stereo stream by their own source stamps (`desync`): when one
// eye runs a few frames behind the other (two capture devices, a lagging grabber), pairing the
// newest left with the newest right image would triangulate the needle from two instants, which
// along the baseline reads as a depth error. This step keeps the last few images of each eye and
// delivers the newest pair whose stamps agree; an in-sync stream passes straight through (one
// image copy per eye, for the history). When no pair agrees the frame is refused (counted), so
// perception sees no fresh data and the task holds.
#pragma once

#include <cstdint>
#include <deque>
#include <optional>

#include "core/time.h"
#include "vision/stereo_source.h"

namespace needlepick {

struct StereoResyncConfig {
  /// Images kept per eye: a lag of up to history − 1 frames is re-paired. Default 5.
  int history = 5;
  /// Largest stamp difference of a pair. Unit: s. Default 0.005.
  double tolerance_s = 0.005;
};

/// Throws std::invalid_argument naming the field.
void validate(const StereoResyncConfig& config);

class StereoResync {
 public:
  explicit StereoResync(const StereoResyncConfig& config = {});

  /// The newest pair with matching stamps once `frame` is added, or nullopt when none matches
  /// yet. The returned pair's capture_stamp is moved back by how much older its stamps are than
  /// the newest stamp of `frame` (so latency counts the lag); seq and the source stamps and
  /// indices are the matched images'. Never delivers the same pair twice.
  std::optional<StereoFrame> push(const StereoFrame& frame);
  void reset();

  std::uint64_t repaired() const { return repaired_; }
  std::uint64_t unmatched() const { return unmatched_; }

 private:
  struct EyeImage {
    cv::Mat image;
    Timestamp stamp{0};
    std::int64_t index = 0;
  };
  static void remember(std::deque<EyeImage>& history, const cv::Mat& image, Timestamp stamp,
                       std::int64_t index, std::size_t limit);

  StereoResyncConfig config_;
  std::deque<EyeImage> left_;
  std::deque<EyeImage> right_;
  std::optional<Timestamp> last_delivered_;
  std::uint64_t repaired_ = 0;
  std::uint64_t unmatched_ = 0;
};

}  // namespace needlepick
