#include "vision/mcap_stereo_source.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>
#include <vector>

namespace needlepick {
namespace {

/// Decodes standard base64 (RFC 4648 §4, the encoding of JSON `bytes` fields in Foxglove's
/// schemas), with or without padding; nullopt for any other character or a bad length.
std::optional<std::vector<unsigned char>> decode_base64(std::string_view text) {
  while (!text.empty() && text.back() == '=') text.remove_suffix(1);
  if (text.size() % 4 == 1) return std::nullopt;
  std::vector<unsigned char> out;
  out.reserve(text.size() / 4 * 3 + 2);
  std::uint32_t bits = 0;
  int count = 0;
  for (const char c : text) {
    int v = -1;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    if (c >= '0' && c <= '9') v = c - '0' + 52;
    if (c == '+') v = 62;
    if (c == '/') v = 63;
    if (v < 0) return std::nullopt;
    bits = (bits << 6) | static_cast<std::uint32_t>(v);
    if (++count == 4) {
      out.push_back(static_cast<unsigned char>(bits >> 16));
      out.push_back(static_cast<unsigned char>(bits >> 8));
      out.push_back(static_cast<unsigned char>(bits));
      bits = 0;
      count = 0;
    }
  }
  if (count == 2) out.push_back(static_cast<unsigned char>(bits >> 4));
  if (count == 3) {
    out.push_back(static_cast<unsigned char>(bits >> 10));
    out.push_back(static_cast<unsigned char>(bits >> 2));
  }
  return out;
}

std::string size_text(cv::Size size) {
  return std::to_string(size.width) + "x" + std::to_string(size.height);
}

}  // namespace

McapStereoSource::McapStereoSource(const McapSourceOptions& options)
    : options_(options), size_(options.width_px, options.height_px) {
  if (options.speed != "recorded" && options.speed != "full") {
    throw std::invalid_argument("mcap source: speed must be recorded or full, not '" +
                                options.speed + "'");
  }
  if (!(options.max_skew_s >= 0.0)) {
    throw std::invalid_argument("mcap source: max_skew_s must be >= 0");
  }
  Result<std::unique_ptr<record::McapReader>> opened = record::McapReader::open(options.file);
  if (!opened) throw std::runtime_error("camera: " + opened.status().message());
  reader_ = std::move(opened).value();

  left_channel_ = find_image_channel(options.left_topic);
  right_channel_ = find_image_channel(options.right_topic);
  left_images_ = image_count(left_channel_, options.left_topic);
  right_images_ = image_count(right_channel_, options.right_topic);
  if (options.speed == "recorded") period_ = recorded_period();
  check_first_images();
  reader_->rewind({left_channel_, right_channel_});
}

std::uint16_t McapStereoSource::find_image_channel(const std::string& topic) const {
  const std::string file = options_.file.string();
  const record::McapChannel* c = reader_->channel(topic);
  if (c == nullptr) {
    std::string topics;
    for (const auto& [id, other] : reader_->channels()) {
      topics += (topics.empty() ? "" : ", ") + other.topic;
    }
    throw std::runtime_error("camera: the recording '" + file + "' has no channel " + topic +
                             " (its channels: " + (topics.empty() ? "none" : topics) + ")");
  }
  if (c->message_encoding != "json") {
    throw std::runtime_error("camera: channel " + topic + " of '" + file + "' is encoded '" +
                             c->message_encoding +
                             "'; the mcap source reads JSON foxglove.CompressedImage");
  }
  if (const auto s = reader_->schemas().find(c->schema_id);
      s != reader_->schemas().end() && s->second.name != "foxglove.CompressedImage") {
    throw std::runtime_error("camera: channel " + topic + " of '" + file + "' holds " +
                             s->second.name +
                             " messages; the mcap source reads foxglove.CompressedImage");
  }
  return c->id;
}

std::uint64_t McapStereoSource::image_count(std::uint16_t channel, const std::string& topic) const {
  Result<std::uint64_t> n = reader_->message_count(channel);
  if (!n) throw std::runtime_error("camera: " + n.status().message());
  if (*n == 0) {
    throw std::runtime_error("camera: the recording '" + options_.file.string() +
                             "' has no image on " + topic);
  }
  return *n;
}

Duration McapStereoSource::recorded_period() const {
  Result<std::vector<std::uint64_t>> times = reader_->log_times(left_channel_);
  if (!times) throw std::runtime_error("camera: " + times.status().message());
  std::vector<std::uint64_t> spacing;
  for (std::size_t i = 1; i < times->size(); ++i) {
    if ((*times)[i] > (*times)[i - 1]) spacing.push_back((*times)[i] - (*times)[i - 1]);
  }
  if (spacing.empty()) return std::chrono::seconds(1);
  std::nth_element(spacing.begin(), spacing.begin() + spacing.size() / 2, spacing.end());
  return Duration(static_cast<std::int64_t>(spacing[spacing.size() / 2]));
}

void McapStereoSource::check_first_images() {
  reader_->rewind({left_channel_, right_channel_});
  bool have_left = false, have_right = false;
  while (!(have_left && have_right)) {
    Result<std::optional<record::McapMessage>> m = reader_->next();
    if (!m) throw std::runtime_error("camera: " + m.status().message());
    if (!m->has_value()) break;
    const bool left = (*m)->channel_id == left_channel_;
    if (left ? have_left : have_right) continue;
    (left ? have_left : have_right) = true;
    Image image{left, 0, (*m)->log_time_ns, std::move((*m)->data)};
    Result<cv::Mat> decoded = decode(image);
    if (!decoded) throw std::runtime_error("camera: " + decoded.status().message());
    if (size_.area() == 0) size_ = decoded->size();
    if (decoded->size() != size_) {
      throw std::runtime_error("camera: the recording '" + options_.file.string() + "' has " +
                               size_text(decoded->size()) + " images on " +
                               (left ? options_.left_topic : options_.right_topic) + ", expected " +
                               size_text(size_) + " (the calibration's image size)");
    }
  }
}

std::string McapStereoSource::describe(const Image& image) const {
  return std::string(image.left ? "left" : "right") + " image " + std::to_string(image.index) +
         " (log time " + std::to_string(image.log_time_ns) + " ns)";
}

Status McapStereoSource::fill(std::size_t count) {
  while (ahead_.size() < count && !reader_done_) {
    Result<std::optional<record::McapMessage>> m = reader_->next();
    if (!m) return m.status();
    if (!m->has_value()) {
      reader_done_ = true;
      break;
    }
    const bool left = (*m)->channel_id == left_channel_;
    ahead_.push_back(
        Image{left, left ? left_seen_++ : right_seen_++, (*m)->log_time_ns, std::move((*m)->data)});
  }
  return Status::ok();
}

Result<cv::Mat> McapStereoSource::decode(const Image& image) const {
  const std::string what =
      "mcap source: " + describe(image) + " of '" + options_.file.string() + "'";
  const nlohmann::json j = nlohmann::json::parse(image.data, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    return Status(StatusCode::kInvalidArgument, what + " is not a JSON object");
  }
  const auto data = j.find("data");
  const auto format = j.find("format");
  if (data == j.end() || !data->is_string()) {
    return Status(StatusCode::kInvalidArgument, what + " has no string field 'data'");
  }
  const std::string format_text =
      format != j.end() && format->is_string() ? format->get<std::string>() : std::string("(none)");
  const std::optional<std::vector<unsigned char>> bytes =
      decode_base64(data->get_ref<const std::string&>());
  if (!bytes) return Status(StatusCode::kInvalidArgument, what + ": 'data' is not base64");
  cv::Mat decoded;
  if (!bytes->empty()) decoded = cv::imdecode(*bytes, cv::IMREAD_COLOR);
  if (decoded.empty()) {
    return Status(StatusCode::kInvalidArgument,
                  what + " does not decode as an image (format " + format_text + ")");
  }
  return decoded;
}

Result<StereoFrame> McapStereoSource::next(Timestamp now) {
  if (exhausted_) return Status(StatusCode::kUnavailable, "mcap source: end of the recording");
  if (Status s = fill(2); !s) {
    // A corrupt part of the file ends the playback: what came before it was delivered.
    exhausted_ = true;
    return Status(StatusCode::kUnavailable, s.message());
  }
  if (ahead_.empty()) {
    exhausted_ = true;
    return Status(StatusCode::kUnavailable, "mcap source: end of the recording after " +
                                                std::to_string(stats_.pairs_delivered) +
                                                " pairs (" + std::to_string(left_seen_) +
                                                " left and " + std::to_string(right_seen_) +
                                                " right images)");
  }
  const Image first = ahead_.front();
  const auto unpaired = [&]() -> Status {
    ahead_.pop_front();
    ++stats_.unpaired;
    return Status(StatusCode::kStale, "mcap source: " + describe(first) + " has no " +
                                          (first.left ? "right" : "left") + " image to pair with");
  };
  if (ahead_.size() < 2 || ahead_[1].left == first.left) return unpaired();
  const Duration skew = abs_difference(Timestamp(static_cast<std::int64_t>(first.log_time_ns)),
                                       Timestamp(static_cast<std::int64_t>(ahead_[1].log_time_ns)));
  if (to_seconds(skew) > options_.max_skew_s) {
    if (Status s = fill(3); !s) {
      exhausted_ = true;
      return Status(StatusCode::kUnavailable, s.message());
    }
    // The image after the second is of the first one's eye and pairs with the second: the
    // first one's partner is missing, not out of step.
    if (ahead_.size() >= 3 && ahead_[2].left == first.left &&
        to_seconds(abs_difference(Timestamp(static_cast<std::int64_t>(ahead_[2].log_time_ns)),
                                  Timestamp(static_cast<std::int64_t>(ahead_[1].log_time_ns)))) <=
            options_.max_skew_s) {
      return unpaired();
    }
    const Image second = ahead_[1];
    ahead_.pop_front();
    ahead_.pop_front();
    ++stats_.out_of_sync;
    return Status(StatusCode::kStale,
                  "mcap source: " + describe(first) + " and " + describe(second) + " are " +
                      std::to_string(to_seconds(skew)) + " s apart (tolerance " +
                      std::to_string(options_.max_skew_s) + " s)");
  }
  const Image& left = first.left ? ahead_[0] : ahead_[1];
  const Image& right = first.left ? ahead_[1] : ahead_[0];
  StereoFrame frame;
  frame.left_index = left.index;
  frame.right_index = right.index;
  frame.left_source_stamp = Timestamp(static_cast<std::int64_t>(left.log_time_ns));
  frame.right_source_stamp = Timestamp(static_cast<std::int64_t>(right.log_time_ns));
  Result<cv::Mat> left_image = decode(left);
  Result<cv::Mat> right_image = left_image ? decode(right) : Result<cv::Mat>(cv::Mat());
  ahead_.pop_front();
  ahead_.pop_front();
  if (!left_image || !right_image) {
    ++stats_.bad_frames;
    return !left_image ? left_image.status() : right_image.status();
  }
  for (const cv::Mat* image : {&*left_image, &*right_image}) {
    if (image->size() != size_) {
      ++stats_.bad_frames;
      return Status(StatusCode::kInvalidArgument,
                    "mcap source: pair " + std::to_string(frame.left_index) + " is " +
                        size_text(image->size()) + ", expected " + size_text(size_));
    }
  }
  frame.left = std::move(left_image).value();
  frame.right = std::move(right_image).value();
  frame.capture_stamp = now;
  frame.seq = next_seq_++;
  ++stats_.pairs_delivered;
  return frame;
}

}  // namespace needlepick
