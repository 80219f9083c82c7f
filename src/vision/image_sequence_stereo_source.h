// Stereo pairs from a folder of numbered image files, e.g. left_000123.png / right_000123.png.
#pragma once

#include <cstdint>
#include <optional>
#include <set>
#include <string>

#include "vision/stereo_source.h"

namespace needlepick {

class ImageSequenceStereoSource final : public StereoSource {
 public:
  /// Scans the folder once; throws std::invalid_argument for a bad pattern and
  /// std::runtime_error when the folder is missing or holds no matching file.
  explicit ImageSequenceStereoSource(const ImageSequenceOptions& options);

  /// Walks the union of indices found for either eye in increasing order; an index present for
  /// one eye only is reported (kStale, counted as unpaired), never paired with a neighbour.
  Result<StereoFrame> next(Timestamp now) override;
  bool exhausted() const override { return position_ == indices_.end(); }
  cv::Size image_size() const override { return size_; }
  const StereoSourceStats& stats() const override { return stats_; }

 private:
  ImageSequenceOptions options_;
  std::set<std::int64_t> left_indices_;
  std::set<std::int64_t> right_indices_;
  std::set<std::int64_t> indices_;
  std::set<std::int64_t>::const_iterator position_;
  cv::Size size_;
  std::uint64_t next_seq_ = 0;
  StereoSourceStats stats_;
};

/// Parses a printf-style pattern with exactly one %d / %0Nd conversion; returns the file name
/// for `index`. Throws std::invalid_argument on a bad pattern.
std::string format_sequence_name(const std::string& pattern, std::int64_t index);
/// The index encoded in `name` if it matches `pattern`.
std::optional<std::int64_t> parse_sequence_name(const std::string& pattern,
                                                const std::string& name);

}  // namespace needlepick
