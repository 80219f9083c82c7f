#include "vision/video_stereo_source.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <string>

namespace needlepick {
namespace {

bool is_device_index(const std::string& s) {
  return !s.empty() &&
         std::all_of(s.begin(), s.end(), [](unsigned char c) { return std::isdigit(c) != 0; });
}

bool looks_like_path(const std::string& uri) {
  return !is_device_index(uri) && uri.find("://") == std::string::npos &&
         uri.find('!') == std::string::npos && uri.find('%') == std::string::npos;
}

/// Opens a V4L2 device, requests the size and rate, and checks what the driver agreed to.
void open_device(cv::VideoCapture& capture, const std::string& device, const char* what,
                 const VideoSourceOptions& o) {
  const bool ok = is_device_index(device) ? capture.open(std::stoi(device), cv::CAP_V4L2)
                                          : capture.open(device, cv::CAP_V4L2);
  if (!ok || !capture.isOpened()) {
    throw std::runtime_error(std::string("camera: cannot open ") + what + " device '" + device +
                             "' with V4L2");
  }
  if (o.width_px > 0 && o.height_px > 0) {
    capture.set(cv::CAP_PROP_FRAME_WIDTH, o.width_px);
    capture.set(cv::CAP_PROP_FRAME_HEIGHT, o.height_px);
  }
  if (o.frame_rate_hz > 0.0) capture.set(cv::CAP_PROP_FPS, o.frame_rate_hz);
  const int width = static_cast<int>(capture.get(cv::CAP_PROP_FRAME_WIDTH));
  const int height = static_cast<int>(capture.get(cv::CAP_PROP_FRAME_HEIGHT));
  const int want_width = o.layout == "side_by_side" ? 2 * o.width_px : o.width_px;
  if (o.width_px > 0 && (width != want_width || height != o.height_px)) {
    throw std::runtime_error(std::string("camera: ") + what + " device '" + device + "' delivers " +
                             std::to_string(width) + "x" + std::to_string(height) +
                             ", not the requested " + std::to_string(want_width) + "x" +
                             std::to_string(o.height_px));
  }
  const double fps = capture.get(cv::CAP_PROP_FPS);
  if (o.frame_rate_hz > 0.0 && std::isfinite(fps) && fps > 0.0 &&
      std::abs(fps - o.frame_rate_hz) > 0.01 * o.frame_rate_hz) {
    throw std::runtime_error(std::string("camera: ") + what + " device '" + device + "' runs at " +
                             std::to_string(fps) + " Hz, not the requested " +
                             std::to_string(o.frame_rate_hz) + " Hz");
  }
}

void open_capture(cv::VideoCapture& capture, const std::string& uri, const char* what,
                  const VideoSourceOptions& options) {
  if (uri.empty()) throw std::runtime_error(std::string("video source: '") + what + "' is empty");
  if (options.api == "v4l2") {
    open_device(capture, uri, what, options);
    return;
  }
  if (options.api == "gstreamer") {
    if (!capture.open(uri, cv::CAP_GSTREAMER) || !capture.isOpened()) {
      throw std::runtime_error(std::string("camera: cannot open the ") + what +
                               " GStreamer pipeline '" + uri +
                               "' (it must end in appsink; OpenCV needs its GStreamer backend)");
    }
    return;
  }
  // A plain file path that does not exist is reported as such; handing it to VideoCapture would
  // make OpenCV probe every backend (cameras, USB, GStreamer) before failing with less to say.
  if (looks_like_path(uri) && !std::filesystem::exists(uri)) {
    throw std::runtime_error(std::string("video source: ") + what + " file '" + uri +
                             "' does not exist");
  }
  const bool ok = is_device_index(uri) ? capture.open(std::stoi(uri)) : capture.open(uri);
  if (!ok || !capture.isOpened()) {
    throw std::runtime_error(std::string("video source: cannot open ") + what + " '" + uri + "'");
  }
}

Timestamp position_stamp(const cv::VideoCapture& capture) {
  const double ms = capture.get(cv::CAP_PROP_POS_MSEC);
  return std::isfinite(ms) ? from_seconds(ms * 1e-3) : Timestamp{0};
}

std::string seconds_text(Timestamp t) { return std::to_string(to_seconds(t)) + " s"; }

}  // namespace

VideoStereoSource::VideoStereoSource(const VideoSourceOptions& options)
    : options_(options), size_(options.width_px, options.height_px) {
  if (options.layout != "two_streams" && options.layout != "side_by_side") {
    throw std::invalid_argument("video source: layout must be two_streams or side_by_side");
  }
  if (!(options.max_skew_s >= 0.0)) {
    throw std::invalid_argument("video source: max_skew_s must be >= 0");
  }
  if (options.api != "any" && options.api != "v4l2" && options.api != "gstreamer") {
    throw std::invalid_argument("video source: api must be any, v4l2 or gstreamer");
  }
  if (!(options.frame_rate_hz >= 0.0)) {
    throw std::invalid_argument("video source: frame_rate_hz must be >= 0");
  }
  side_by_side_ = options.layout == "side_by_side";
  open_capture(left_, options.left, side_by_side_ ? "side-by-side stream" : "left stream", options);
  if (!side_by_side_) open_capture(right_, options.right, "right stream", options);
  // The size each stream says it has (files and devices know it once open; a GStreamer pipeline
  // may say 0 until its first frame, checked frame by frame then).
  const auto check_reported = [&](cv::VideoCapture& capture, const std::string& uri,
                                  const char* eye) {
    int width = static_cast<int>(capture.get(cv::CAP_PROP_FRAME_WIDTH));
    const int height = static_cast<int>(capture.get(cv::CAP_PROP_FRAME_HEIGHT));
    if (width <= 0 || height <= 0) return;
    if (side_by_side_) width /= 2;
    if (size_.area() == 0) size_ = cv::Size(width, height);
    if (cv::Size(width, height) != size_) {
      throw std::runtime_error(std::string("camera: ") + eye + " '" + uri + "' is " +
                               std::to_string(width) + "x" + std::to_string(height) +
                               (side_by_side_ ? " per eye" : "") + ", expected " +
                               std::to_string(size_.width) + "x" + std::to_string(size_.height));
    }
  };
  check_reported(left_, options.left, side_by_side_ ? "side-by-side stream" : "left stream");
  if (!side_by_side_) check_reported(right_, options.right, "right stream");
  if (options.api == "any" && looks_like_path(options.left)) {
    // A recorded file: delivered at its own rate, as the camera recorded it.
    const double fps = left_.get(cv::CAP_PROP_FPS);
    const double rate = options.frame_rate_hz > 0.0       ? options.frame_rate_hz
                        : std::isfinite(fps) && fps > 0.0 ? fps
                                                          : 25.0;
    period_ = from_seconds(1.0 / rate);
  }
}

Result<StereoFrame> VideoStereoSource::next(Timestamp now) {
  if (exhausted_) return Status(StatusCode::kUnavailable, "video source: end of stream");
  return side_by_side_ ? next_side_by_side(now) : next_two_streams(now);
}

Result<StereoFrame> VideoStereoSource::next_two_streams(Timestamp now) {
  // Grab both before decoding either, so that live devices are sampled as close together as
  // the driver allows.
  const bool left_ok = left_.grab();
  const bool right_ok = right_.grab();
  if (!left_ok && !right_ok) {
    exhausted_ = true;
    return Status(StatusCode::kUnavailable, "video source: both streams ended after " +
                                                std::to_string(left_count_) + " left and " +
                                                std::to_string(right_count_) + " right frames");
  }
  if (left_ok != right_ok) {
    // Each frame of the surviving eye is reported on its own; it has no partner.
    ++stats_.unpaired;
    const std::int64_t index = left_ok ? left_count_++ : right_count_++;
    return Status(StatusCode::kStale, std::string("video source: ") + (left_ok ? "right" : "left") +
                                          " stream has no frame to pair with " +
                                          (left_ok ? "left" : "right") + " frame " +
                                          std::to_string(index));
  }
  StereoFrame frame;
  frame.left_index = left_count_++;
  frame.right_index = right_count_++;
  frame.left_source_stamp = position_stamp(left_);
  frame.right_source_stamp = position_stamp(right_);
  const Duration skew = abs_difference(frame.left_source_stamp, frame.right_source_stamp);
  if (to_seconds(skew) > options_.max_skew_s) {
    ++stats_.out_of_sync;
    return Status(StatusCode::kStale, "video source: frame " + std::to_string(frame.left_index) +
                                          " out of sync: left " +
                                          seconds_text(frame.left_source_stamp) + ", right " +
                                          seconds_text(frame.right_source_stamp) + " (tolerance " +
                                          std::to_string(options_.max_skew_s) + " s)");
  }
  if (!left_.retrieve(left_raw_) || left_raw_.empty() || !right_.retrieve(right_raw_) ||
      right_raw_.empty()) {
    ++stats_.bad_frames;
    return Status(StatusCode::kInvalidArgument,
                  "video source: cannot decode frame " + std::to_string(frame.left_index));
  }
  if (Status s = check_size(left_raw_, "left"); !s) return s;
  if (Status s = check_size(right_raw_, "right"); !s) return s;
  // The capture reuses its buffers; a queued frame must own its pixels.
  frame.left = left_raw_.clone();
  frame.right = right_raw_.clone();
  return finish(std::move(frame), now);
}

Result<StereoFrame> VideoStereoSource::next_side_by_side(Timestamp now) {
  if (!left_.read(left_raw_) || left_raw_.empty()) {
    exhausted_ = true;
    return Status(StatusCode::kUnavailable,
                  "video source: stream ended after " + std::to_string(left_count_) + " frames");
  }
  StereoFrame frame;
  frame.left_index = frame.right_index = left_count_++;
  frame.left_source_stamp = frame.right_source_stamp = position_stamp(left_);
  if (left_raw_.cols % 2 != 0) {
    ++stats_.bad_frames;
    return Status(StatusCode::kInvalidArgument, "video source: side-by-side frame width " +
                                                    std::to_string(left_raw_.cols) + " is odd");
  }
  const int half = left_raw_.cols / 2;
  const cv::Mat left_half = left_raw_(cv::Rect(0, 0, half, left_raw_.rows));
  if (Status s = check_size(left_half, "left"); !s) return s;
  frame.left = left_half.clone();
  frame.right = left_raw_(cv::Rect(half, 0, half, left_raw_.rows)).clone();
  return finish(std::move(frame), now);
}

Status VideoStereoSource::check_size(const cv::Mat& image, const char* eye) {
  if (image.type() != CV_8UC3) {
    ++stats_.bad_frames;
    return Status(StatusCode::kInvalidArgument,
                  std::string("video source: ") + eye + " frame is not 8-bit BGR");
  }
  if (size_.area() == 0) size_ = image.size();
  if (image.size() != size_) {
    ++stats_.bad_frames;
    return Status(StatusCode::kInvalidArgument,
                  std::string("video source: ") + eye + " frame is " + std::to_string(image.cols) +
                      "x" + std::to_string(image.rows) + ", expected " +
                      std::to_string(size_.width) + "x" + std::to_string(size_.height));
  }
  return Status::ok();
}

Result<StereoFrame> VideoStereoSource::finish(StereoFrame frame, Timestamp now) {
  frame.capture_stamp = now;
  frame.seq = next_seq_++;
  ++stats_.pairs_delivered;
  return frame;
}

}  // namespace needlepick
