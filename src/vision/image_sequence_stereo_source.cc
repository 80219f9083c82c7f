#include "vision/image_sequence_stereo_source.h"

#include <cctype>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>
#include <string>

namespace needlepick {
namespace {

struct Pattern {
  std::string prefix;
  std::string suffix;
  int width = 0;  // zero-padded width, 0 for plain %d
};

Pattern parse_pattern(const std::string& pattern) {
  const std::size_t percent = pattern.find('%');
  if (percent == std::string::npos) {
    throw std::invalid_argument("image sequence pattern '" + pattern + "' has no %d");
  }
  std::size_t i = percent + 1;
  Pattern p;
  if (i < pattern.size() && pattern[i] == '0') ++i;
  while (i < pattern.size() && std::isdigit(static_cast<unsigned char>(pattern[i])) != 0) {
    p.width = p.width * 10 + (pattern[i] - '0');
    ++i;
  }
  if (i >= pattern.size() || pattern[i] != 'd' || p.width > 18) {
    throw std::invalid_argument("image sequence pattern '" + pattern +
                                "' needs one %d or %0Nd conversion");
  }
  p.prefix = pattern.substr(0, percent);
  p.suffix = pattern.substr(i + 1);
  if (p.suffix.find('%') != std::string::npos || p.prefix.find('/') != std::string::npos ||
      p.suffix.find('/') != std::string::npos) {
    throw std::invalid_argument("image sequence pattern '" + pattern +
                                "' must be a plain file name with exactly one conversion");
  }
  return p;
}

}  // namespace

std::string format_sequence_name(const std::string& pattern, std::int64_t index) {
  const Pattern p = parse_pattern(pattern);
  std::string digits = std::to_string(index);
  if (digits.size() < static_cast<std::size_t>(p.width)) {
    digits.insert(0, static_cast<std::size_t>(p.width) - digits.size(), '0');
  }
  return p.prefix + digits + p.suffix;
}

std::optional<std::int64_t> parse_sequence_name(const std::string& pattern,
                                                const std::string& name) {
  const Pattern p = parse_pattern(pattern);
  if (name.size() <= p.prefix.size() + p.suffix.size()) return std::nullopt;
  if (name.compare(0, p.prefix.size(), p.prefix) != 0) return std::nullopt;
  if (name.compare(name.size() - p.suffix.size(), p.suffix.size(), p.suffix) != 0) {
    return std::nullopt;
  }
  const std::string digits =
      name.substr(p.prefix.size(), name.size() - p.prefix.size() - p.suffix.size());
  if (digits.size() > 18) return std::nullopt;
  for (char c : digits) {
    if (std::isdigit(static_cast<unsigned char>(c)) == 0) return std::nullopt;
  }
  return std::stoll(digits);
}

ImageSequenceStereoSource::ImageSequenceStereoSource(const ImageSequenceOptions& options)
    : options_(options), size_(options.width_px, options.height_px) {
  if (!(options.frame_rate_hz > 0.0)) {
    throw std::invalid_argument("image sequence: frame_rate_hz must be positive");
  }
  parse_pattern(options.left_pattern);
  parse_pattern(options.right_pattern);
  if (!std::filesystem::is_directory(options.directory)) {
    throw std::runtime_error("image sequence: '" + options.directory.string() +
                             "' is not a directory");
  }
  for (const auto& entry : std::filesystem::directory_iterator(options.directory)) {
    if (!entry.is_regular_file()) continue;
    const std::string name = entry.path().filename().string();
    if (auto i = parse_sequence_name(options.left_pattern, name)) left_indices_.insert(*i);
    if (auto i = parse_sequence_name(options.right_pattern, name)) right_indices_.insert(*i);
  }
  indices_ = left_indices_;
  indices_.insert(right_indices_.begin(), right_indices_.end());
  if (indices_.empty()) {
    throw std::runtime_error("image sequence: no file in '" + options.directory.string() +
                             "' matches '" + options.left_pattern + "' or '" +
                             options.right_pattern + "'");
  }
  position_ = indices_.begin();
}

Result<StereoFrame> ImageSequenceStereoSource::next(Timestamp now) {
  if (exhausted()) return Status(StatusCode::kUnavailable, "image sequence: no more pairs");
  const std::int64_t index = *position_++;
  const bool has_left = left_indices_.count(index) != 0;
  const bool has_right = right_indices_.count(index) != 0;
  const std::string left_name = format_sequence_name(options_.left_pattern, index);
  const std::string right_name = format_sequence_name(options_.right_pattern, index);
  if (!has_left || !has_right) {
    ++stats_.unpaired;
    return Status(StatusCode::kStale, "image sequence: frame " + std::to_string(index) +
                                          " is unpaired: " + (has_left ? right_name : left_name) +
                                          " is missing");
  }
  StereoFrame frame;
  frame.left = cv::imread((options_.directory / left_name).string(), cv::IMREAD_COLOR);
  frame.right = cv::imread((options_.directory / right_name).string(), cv::IMREAD_COLOR);
  if (frame.left.empty() || frame.right.empty()) {
    ++stats_.bad_frames;
    return Status(StatusCode::kInvalidArgument,
                  "image sequence: cannot decode " + (frame.left.empty() ? left_name : right_name));
  }
  if (size_.area() == 0) size_ = frame.left.size();
  if (frame.left.size() != size_ || frame.right.size() != size_) {
    ++stats_.bad_frames;
    return Status(StatusCode::kInvalidArgument, "image sequence: frame " + std::to_string(index) +
                                                    " is not " + std::to_string(size_.width) + "x" +
                                                    std::to_string(size_.height) + " in both eyes");
  }
  frame.capture_stamp = now;
  frame.seq = next_seq_++;
  frame.left_index = frame.right_index = index;
  frame.left_source_stamp = frame.right_source_stamp =
      from_seconds(static_cast<double>(index) / options_.frame_rate_hz);
  ++stats_.pairs_delivered;
  return frame;
}

}  // namespace needlepick
