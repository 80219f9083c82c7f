// Stereo pairs from image files: a folder of numbered files (left_000123.png / right_000123.png,
// paired by number), or two globs (each eye's files sorted by name, paired by position).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "vision/stereo_source.h"

namespace needlepick {

class ImageSequenceStereoSource final : public StereoSource {
 public:
  /// Scans the folder (or expands the globs) once; throws std::invalid_argument for a bad
  /// pattern and std::runtime_error when the folder is missing, nothing matches, or the first
  /// pair cannot be read or is not the expected size (naming the eye and the file).
  explicit ImageSequenceStereoSource(const ImageSequenceOptions& options);

  /// Walks the union of indices found for either eye in increasing order; an index present for
  /// one eye only is reported (kStale, counted as unpaired), never paired with a neighbour.
  Result<StereoFrame> next(Timestamp now) override;
  bool exhausted() const override { return position_ >= entries_.size(); }
  cv::Size image_size() const override { return size_; }
  const StereoSourceStats& stats() const override { return stats_; }
  /// Delivered at frame_rate_hz.
  std::optional<Duration> frame_period() const override {
    return from_seconds(1.0 / options_.frame_rate_hz);
  }
  /// Pairs (or unpaired files) the source will walk through.
  std::size_t size() const { return entries_.size(); }

 private:
  struct Entry {
    std::int64_t index = 0;
    std::filesystem::path left, right;
    bool has_left = false, has_right = false;
  };
  void scan_folder();
  void expand_globs();
  void check_first_pair();

  ImageSequenceOptions options_;
  std::vector<Entry> entries_;
  std::size_t position_ = 0;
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
