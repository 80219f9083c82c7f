// Where stereo frame pairs come from: a video (two files/devices or one side-by-side stream),
// a folder of image pairs, an MCAP recording's image channels, or (in firmware_sim) the
// simulated endoscope. Sources are plain objects polled by the pipeline; they own no threads. A
// pair whose eyes do not belong together (one side missing, indices or timestamps apart by more
// than the tolerance) is never delivered: `next()` reports it as a kStale status and counts it, and
// the following call moves on.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "core/status.h"
#include "core/time.h"

namespace needlepick {

/// One synchronised pair of images. Owns its pixels (never aliases a source's buffer), so it
/// can be queued.
struct StereoFrame {
  /// 8-bit BGR images of the left (E) and right (F) eye, same size.
  cv::Mat left;
  cv::Mat right;
  /// When the pair entered the pipeline, on the pipeline's clock; latency is measured from here.
  Timestamp capture_stamp{0};
  /// Increases by one per delivered pair, starting at 0.
  std::uint64_t seq = 0;
  /// Stamps reported by each eye's own source (video position, file index / frame rate, or the
  /// simulator's render time); comparable only with each other.
  Timestamp left_source_stamp{0};
  Timestamp right_source_stamp{0};
  /// Frame index of each eye within its source.
  std::int64_t left_index = 0;
  std::int64_t right_index = 0;
};

/// Counters every source keeps; read them to report dropped or unpaired frames.
struct StereoSourceStats {
  std::uint64_t pairs_delivered = 0;
  /// One eye had a frame and the other did not (missing file, one stream ended first).
  std::uint64_t unpaired = 0;
  /// Both eyes had a frame but their indices or stamps disagreed beyond the tolerance.
  std::uint64_t out_of_sync = 0;
  /// Frames that could not be decoded or had the wrong size.
  std::uint64_t bad_frames = 0;
};

class StereoSource {
 public:
  virtual ~StereoSource() = default;

  /// The next synchronised pair, stamped `now`. Errors:
  ///   kStale        this pair was unpaired or out of sync (counted); call again for the next;
  ///   kInvalidArgument  a frame could not be decoded or has the wrong size (counted);
  ///   kUnavailable  the source is exhausted or the device is gone (`exhausted()` is true).
  virtual Result<StereoFrame> next(Timestamp now) = 0;
  /// True once the source can deliver nothing more.
  virtual bool exhausted() const = 0;
  /// Size of each eye's image.
  virtual cv::Size image_size() const = 0;
  virtual const StereoSourceStats& stats() const = 0;
  /// How often to ask for a pair: recorded sources (files, image folders, the simulator) are
  /// paced at their frame rate by the caller; live ones (devices, capture pipelines) return
  /// nullopt because `next()` blocks until the driver has the next frame.
  virtual std::optional<Duration> frame_period() const { return std::nullopt; }
  /// True for a recording played as fast as it is consumed: frame_period() is nullopt and
  /// next() never blocks, so the caller asks for a pair only once the previous one was taken
  /// (a live source would drop pairs instead). Default false.
  virtual bool paced_by_consumer() const { return false; }
};

/// Options of VideoStereoSource.
struct VideoSourceOptions {
  /// "two_streams": `left` and `right` are separate files or devices; "side_by_side": `left`
  /// holds both eyes, left half left eye. Default "two_streams".
  std::string layout = "two_streams";
  /// File path, URL, GStreamer pipeline, or a device index written as digits ("0").
  std::string left;
  std::string right;
  /// Largest difference between the two eyes' stream positions still paired. Unit: s.
  /// Default 0.02 (half a frame at 25 fps).
  double max_skew_s = 0.02;
  /// Expected per-eye image size; 0x0 accepts whatever the first frame has. Unit: px.
  int width_px = 0;
  int height_px = 0;
  /// OpenCV capture backend: "any" (files; OpenCV picks), "v4l2" (Linux video devices such as
  /// /dev/video0: the size and rate below are requested and then checked), "gstreamer" (one
  /// pipeline per eye ending in appsink). Default "any".
  std::string api = "any";
  /// Frame rate requested from a device (v4l2), or used to pace a file whose container does
  /// not say; 0 asks for nothing and uses the file's own rate. Unit: Hz. Default 0.
  double frame_rate_hz = 0.0;
};

/// Options of ImageSequenceStereoSource.
struct ImageSequenceOptions {
  /// Folder holding the images.
  std::filesystem::path directory;
  /// printf-style file name patterns with one integer conversion (%d or %0Nd), the frame index.
  /// Defaults "left_%06d.png" and "right_%06d.png".
  std::string left_pattern = "left_%06d.png";
  std::string right_pattern = "right_%06d.png";
  /// Alternatively, two shell globs (e.g. "rec/left/*.png"); when both are set they replace
  /// `directory` and the patterns: the files of each eye are sorted by name and paired by
  /// position, and a pair's index is its position.
  std::string left_glob;
  std::string right_glob;
  /// Frame rate used to turn indices into source stamps. Unit: Hz. Default 25.
  double frame_rate_hz = 25.0;
  /// Expected per-eye image size; 0x0 accepts whatever the first image has. Unit: px.
  int width_px = 0;
  int height_px = 0;
};

/// Options of McapStereoSource.
struct McapSourceOptions {
  /// The MCAP recording (e.g. of `needlepick run --record`).
  std::filesystem::path file;
  /// Channels of foxglove.CompressedImage messages (JSON) of each eye. Defaults
  /// "/camera/left/image" and "/camera/right/image", as `run` records them.
  std::string left_topic = "/camera/left/image";
  std::string right_topic = "/camera/right/image";
  /// "recorded": delivered at the recording's frame spacing (the median spacing of its left
  /// images); "full": as fast as the caller takes them. Default "recorded".
  std::string speed = "recorded";
  /// Largest difference between the log times of a left and a right image still paired.
  /// Unit: s. Default 0.02.
  double max_skew_s = 0.02;
  /// Expected per-eye image size; 0x0 accepts whatever the first images have. Unit: px.
  int width_px = 0;
  int height_px = 0;
};

/// Options of the simulated endoscope, the "sim" kind (built by the simulation, which registers
/// it with register_stereo_source_kind; vision does not implement it).
struct SimSourceOptions {
  /// The renderer (camera) file and the scene file of the simulation.
  std::filesystem::path renderer_file;
  std::filesystem::path scene_file;
  /// The shipped configuration, against which the renderer file's own paths are resolved.
  std::filesystem::path config_dir;
  /// Seed of the scene's random processes. Default 1.
  std::uint64_t seed = 1;
  /// The calibrated per-eye image size the camera must deliver, and where it was configured
  /// (named in the error when the renderer file asks for another size). Unit: px.
  int width_px = 0;
  int height_px = 0;
  std::string size_origin;
};

/// Which source to build, as read from the system configuration.
struct StereoSourceConfig {
  /// "video", "image_sequence", "mcap", or a kind registered by another module ("sim").
  std::string kind = "video";
  VideoSourceOptions video;
  ImageSequenceOptions image_sequence;
  McapSourceOptions mcap;
  SimSourceOptions sim;
};

/// Builders for kinds this library does not implement (the simulated endoscope lives in
/// firmware_sim, which vision must not depend on).
using StereoSourceMaker = std::function<std::unique_ptr<StereoSource>(const StereoSourceConfig&)>;
using StereoSourceMakers = std::map<std::string, StereoSourceMaker, std::less<>>;

/// Adds the kind `kind` to make_stereo_source, replacing one of that name. The simulation
/// registers "sim" this way. Call it at start-up, before any thread calls make_stereo_source.
void register_stereo_source_kind(const std::string& kind, StereoSourceMaker maker);

/// Builds the configured source from `extra`, then the registered kinds, then the built-in
/// ones; throws std::invalid_argument for an unknown kind and std::runtime_error when the files
/// or devices cannot be opened.
std::unique_ptr<StereoSource> make_stereo_source(const StereoSourceConfig& config,
                                                 const StereoSourceMakers& extra = {});

}  // namespace needlepick
