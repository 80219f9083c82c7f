// Stereo pairs played back from an MCAP recording: the foxglove.CompressedImage messages (JSON,
// base64 JPEG or PNG) of a left and a right image channel, as `needlepick run --record` writes
// them, so that perception can be run again on the images of an earlier grasp.
//
// The eyes are paired by their messages' log times (the recorder stamps both eyes of one frame
// with that frame's capture time), walking the two channels' messages in file order: a left and
// a right image next to each other whose log times differ by at most max_skew_s are a pair.
// Two next to each other but further apart are refused and counted as out_of_sync — unless the
// first one's partner is missing and the second pairs with the image after it, when the first
// is counted as unpaired, as is an image followed by another of its own eye.
#pragma once

#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>

#include "record/mcap_reader.h"
#include "vision/stereo_source.h"

namespace needlepick {

class McapStereoSource final : public StereoSource {
 public:
  /// Opens the recording and decodes its first left and right images. Throws
  /// std::invalid_argument for bad options, std::runtime_error naming the file and what is
  /// wrong: not a readable MCAP file, a channel missing, not JSON or not CompressedImage, no
  /// image on a channel, a first image that does not decode or is not the expected size.
  explicit McapStereoSource(const McapSourceOptions& options);

  /// The next pair; left and right source stamps are the images' log times (ns since the
  /// recorder's epoch), their indices the images' positions on their channels.
  Result<StereoFrame> next(Timestamp now) override;
  bool exhausted() const override { return exhausted_; }
  cv::Size image_size() const override { return size_; }
  const StereoSourceStats& stats() const override { return stats_; }
  /// speed "recorded": the median spacing of the recording's left images (1 s when it has a
  /// single one); "full": nullopt.
  std::optional<Duration> frame_period() const override { return period_; }
  bool paced_by_consumer() const override { return !period_.has_value(); }

  /// Images on the left and right channels of the recording.
  std::uint64_t left_images() const { return left_images_; }
  std::uint64_t right_images() const { return right_images_; }
  /// Whether the recording had a summary (else it was scanned: a recording that did not finish)
  /// and, without one, where its readable part ends ("" when it is complete).
  bool indexed() const { return reader_->has_summary(); }
  const std::string& truncation() const { return reader_->truncation(); }

 private:
  struct Image {
    bool left = false;
    std::int64_t index = 0;  // position on its channel
    std::uint64_t log_time_ns = 0;
    std::string data;
  };
  /// Steps of the constructor, each throwing std::runtime_error naming the recording.
  /// The id of `topic`'s channel, which must hold JSON foxglove.CompressedImage messages.
  std::uint16_t find_image_channel(const std::string& topic) const;
  /// How many images `channel` holds (at least one).
  std::uint64_t image_count(std::uint16_t channel, const std::string& topic) const;
  /// The median spacing of the left images' log times (1 s when they have none).
  Duration recorded_period() const;
  /// The first image of each eye must decode and have the expected size (adopted when not
  /// given): a recording of another camera stops start-up here, not pair after pair.
  void check_first_images();
  /// Reads image messages until `count` are waiting (fewer at the end of the recording).
  Status fill(std::size_t count);
  Result<cv::Mat> decode(const Image& image) const;
  std::string describe(const Image& image) const;

  McapSourceOptions options_;
  std::unique_ptr<record::McapReader> reader_;
  std::uint16_t left_channel_ = 0;
  std::uint16_t right_channel_ = 0;
  std::uint64_t left_images_ = 0;
  std::uint64_t right_images_ = 0;
  std::int64_t left_seen_ = 0;
  std::int64_t right_seen_ = 0;
  std::deque<Image> ahead_;
  bool reader_done_ = false;
  cv::Size size_;
  std::optional<Duration> period_;
  bool exhausted_ = false;
  std::uint64_t next_seq_ = 0;
  StereoSourceStats stats_;
};

}  // namespace needlepick
