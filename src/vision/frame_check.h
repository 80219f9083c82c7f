// Checks on each stereo pair before perception uses it: a camera that has frozen
// (the driver keeps delivering the same image with fresh stamps) and a pair whose eyes were
// captured at different times. Either would give the task a needle pose that looks fresh but
// is not, so perception refuses such a pair and its output ages until the task holds.
//
// A frozen camera is recognised by bit-identical images: a real sensor (and the simulated one,
// whose noise is on by default) never repeats a frame exactly. Only a few rows are compared
// (evenly spaced; noise makes every row differ), so the check costs microseconds, not a full
// image comparison. Turn it off (max_identical_frames 0) for noiseless synthetic input of a
// static scene, which would otherwise be refused.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "core/status.h"
#include "core/time.h"
#include "vision/stereo_source.h"

namespace needlepick {

struct FrameCheckConfig {
  /// A pair identical to the previous one in both eyes this many times in a row means the camera
  /// froze: refuse it and every following identical pair. 0 turns the check off. Default 1
  /// (every exact repeat is refused: it carries no new information but a fresh stamp).
  int max_identical_frames = 1;
  /// Rows compared per eye. Default 16.
  int sampled_rows = 16;
  /// Largest difference between the eyes' own source stamps. Unit: s. Default 0.02 (half a
  /// frame at 25 fps).
  double max_stereo_skew_s = 0.02;
};

/// Throws std::invalid_argument naming the field.
void validate(const FrameCheckConfig& config);

class FrameCheck {
 public:
  explicit FrameCheck(const FrameCheckConfig& config = {});

  /// ok, or kUnavailable ("camera frozen: …") / kInvalidArgument ("left/right out of sync: …").
  /// `frame` must hold two 8-bit images of the same size (checked by the caller).
  Status check(const StereoFrame& frame);
  void reset();

  /// Consecutive identical pairs seen so far (0 after a changed pair).
  int identical_run() const { return identical_run_; }
  std::uint64_t frozen_frames() const { return frozen_frames_; }
  std::uint64_t skewed_frames() const { return skewed_frames_; }

 private:
  // Copies the sampled rows of both eyes into `out`.
  void sample(const StereoFrame& frame, std::vector<unsigned char>& out) const;

  FrameCheckConfig config_;
  std::vector<unsigned char> previous_;
  std::vector<unsigned char> current_;
  bool have_previous_ = false;
  int identical_run_ = 0;
  std::uint64_t frozen_frames_ = 0;
  std::uint64_t skewed_frames_ = 0;
};

}  // namespace needlepick
