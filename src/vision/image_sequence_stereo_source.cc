#include "vision/image_sequence_stereo_source.h"

#include <glob.h>

#include <algorithm>
#include <cctype>
#include <opencv2/imgcodecs.hpp>
#include <set>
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
  if (!options.left_glob.empty() || !options.right_glob.empty()) {
    expand_globs();
  } else {
    scan_folder();
  }
  check_first_pair();
}

void ImageSequenceStereoSource::scan_folder() {
  parse_pattern(options_.left_pattern);
  parse_pattern(options_.right_pattern);
  if (!std::filesystem::is_directory(options_.directory)) {
    throw std::runtime_error("image sequence: '" + options_.directory.string() +
                             "' is not a directory");
  }
  std::set<std::int64_t> left, right;
  for (const auto& entry : std::filesystem::directory_iterator(options_.directory)) {
    if (!entry.is_regular_file()) continue;
    const std::string name = entry.path().filename().string();
    if (auto i = parse_sequence_name(options_.left_pattern, name)) left.insert(*i);
    if (auto i = parse_sequence_name(options_.right_pattern, name)) right.insert(*i);
  }
  std::set<std::int64_t> indices = left;
  indices.insert(right.begin(), right.end());
  if (indices.empty()) {
    throw std::runtime_error("image sequence: no file in '" + options_.directory.string() +
                             "' matches '" + options_.left_pattern + "' or '" +
                             options_.right_pattern + "'");
  }
  for (const std::int64_t i : indices) {
    Entry e;
    e.index = i;
    e.left = options_.directory / format_sequence_name(options_.left_pattern, i);
    e.right = options_.directory / format_sequence_name(options_.right_pattern, i);
    e.has_left = left.count(i) != 0;
    e.has_right = right.count(i) != 0;
    entries_.push_back(std::move(e));
  }
}

namespace {

/// The regular files matching a shell glob, sorted by name. glob(3) from the C library: the
/// standard library has no glob.
std::vector<std::filesystem::path> expand(const std::string& pattern, const char* eye) {
  if (pattern.empty()) {
    throw std::invalid_argument(std::string("image sequence: the ") + eye + " glob is empty");
  }
  glob_t g{};
  const int rc = ::glob(pattern.c_str(), GLOB_ERR, nullptr, &g);
  std::vector<std::filesystem::path> files;
  if (rc == 0) {
    for (std::size_t i = 0; i < g.gl_pathc; ++i) {
      const std::filesystem::path p(g.gl_pathv[i]);
      std::error_code ec;
      if (std::filesystem::is_regular_file(p, ec)) files.push_back(p);
    }
  }
  ::globfree(&g);
  if (rc != 0 && rc != GLOB_NOMATCH) {
    throw std::runtime_error(std::string("image sequence: cannot read the ") + eye + " glob '" +
                             pattern + "'");
  }
  if (files.empty()) {
    throw std::runtime_error(std::string("image sequence: no file matches the ") + eye + " glob '" +
                             pattern + "'");
  }
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace

void ImageSequenceStereoSource::expand_globs() {
  const std::vector<std::filesystem::path> left = expand(options_.left_glob, "left");
  const std::vector<std::filesystem::path> right = expand(options_.right_glob, "right");
  const std::size_t n = std::max(left.size(), right.size());
  for (std::size_t i = 0; i < n; ++i) {
    Entry e;
    e.index = static_cast<std::int64_t>(i);
    e.has_left = i < left.size();
    e.has_right = i < right.size();
    if (e.has_left) e.left = left[i];
    if (e.has_right) e.right = right[i];
    entries_.push_back(std::move(e));
  }
}

void ImageSequenceStereoSource::check_first_pair() {
  const auto first = std::find_if(entries_.begin(), entries_.end(),
                                  [](const Entry& e) { return e.has_left && e.has_right; });
  if (first == entries_.end()) {
    throw std::runtime_error("image sequence: no frame has both a left and a right image");
  }
  for (const auto& [path, eye] :
       {std::pair{first->left, "left"}, std::pair{first->right, "right"}}) {
    const cv::Mat image = cv::imread(path.string(), cv::IMREAD_COLOR);
    if (image.empty()) {
      throw std::runtime_error(std::string("image sequence: cannot decode the ") + eye +
                               " image '" + path.string() + "'");
    }
    if (size_.area() == 0) size_ = image.size();
    if (image.size() != size_) {
      throw std::runtime_error(std::string("camera: the ") + eye + " image '" + path.string() +
                               "' is " + std::to_string(image.cols) + "x" +
                               std::to_string(image.rows) + ", expected " +
                               std::to_string(size_.width) + "x" + std::to_string(size_.height));
    }
  }
}

Result<StereoFrame> ImageSequenceStereoSource::next(Timestamp now) {
  if (exhausted()) return Status(StatusCode::kUnavailable, "image sequence: no more pairs");
  const Entry& e = entries_[position_++];
  const std::int64_t index = e.index;
  const std::string left_name = e.left.filename().string();
  const std::string right_name = e.right.filename().string();
  if (!e.has_left || !e.has_right) {
    ++stats_.unpaired;
    const std::string missing = !e.has_left ? (e.left.empty() ? "the left image" : left_name)
                                            : (e.right.empty() ? "the right image" : right_name);
    return Status(StatusCode::kStale, "image sequence: frame " + std::to_string(index) +
                                          " is unpaired: " + missing + " is missing");
  }
  StereoFrame frame;
  frame.left = cv::imread(e.left.string(), cv::IMREAD_COLOR);
  frame.right = cv::imread(e.right.string(), cv::IMREAD_COLOR);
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
