// The simulated stereo endoscope's renderer: OpenCV drawing of projected geometry,
// no GPU. The static workspace (three checkerboards) is ray-cast once per eye, supersampled
// through the exact distorted camera model, and cached; every frame copies it and draws only
// the dynamic solids — the needle as a shaded metallic tube with three green marker bands, the
// assistant's grasper and the PSM instrument (shaft with a blue tool band, wrist, two jaws) —
// as anti-aliased polygons in depth order (painter's algorithm over short pieces), so the
// instruments occlude the needle when in front. Then blur, vignetting, white balance and sensor
// read + shot noise (render_sensor.h), and a JPEG round trip per eye (the capture path).
// Lighting: one light at the endoscope tip, Lambert plus energy-normalised Blinn-Phong
// highlights (saturating glints on the steel wire and on the markers' gloss), inverse-square
// falloff, shadows cast by the instruments. Motion blur: a frame that follows the previous one
// (next frame index) integrates the solids' motion over the exposure time, drawn as sub-frames
// interpolated between the two states (constant velocity; the exposure closes at the frame's
// state). Each frame also yields its exact ground truth (of the frame's own state).
//
// Calibration mode renders a chessboard at a given pose on a plain background, with the true
// corner pixels, for `needlepick calibrate simulate`.
//
// Frames: E left camera, F right camera (pose from the StereoRig), N needle,
// T instrument jaw tip, G assistant's grasper tip, W workspace, B a calibration board.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "core/frames.h"
#include "core/time.h"
#include "firmware_sim/world/needle.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/scene_config.h"
#include "vision/stereo_rig.h"

namespace needlepick::sim_world {

/// The PSM instrument as the renderer sees it, in E.
struct InstrumentInView {
  /// Jaw tip T (see grasp_model.h for the jaw frame).
  Pose X_ET = Pose::Identity();
  /// The shaft runs from where it enters (the RCM) to the wrist-pitch point. Unit: m.
  Vector3 p_E_rcm = Vector3::Zero();
  Vector3 p_E_wrist = Vector3::Zero();
  /// Jaw opening. Unit: rad.
  double jaw_angle_rad = 0.0;
};

/// What is in front of the endoscope at one instant, in E. Anything absent is not drawn.
struct RenderState {
  Timestamp stamp{0};
  std::optional<Pose> X_EN;
  std::optional<Pose> X_EG;
  std::optional<InstrumentInView> instrument;
};

/// The scene's current content in E (needle, grasper and instrument all present).
RenderState render_state(const SceneSnapshot& snapshot, const Pose& X_WE);
RenderState render_state(const Scene& scene);

/// Ground truth in one eye's image. Pixels are distorted image coordinates, pixel centres at
/// integers (OpenCV's convention).
struct EyeTruth {
  /// Projection of each marker centre (tip, middle, tail). Unit: px.
  std::array<cv::Point2d, kMarkerCount> marker_px{};
  /// Fraction of each band's centreline samples that fall inside the image and are not hidden
  /// by the instrument or the grasper (ray test against their solids), in [0, 1]; 0 without a
  /// needle.
  std::array<double, kMarkerCount> marker_visibility{};
  /// Projection of the jaw tip T, and whether it falls inside the image and in front of the
  /// eye. Unit: px.
  cv::Point2d tool_tip_px;
  bool tool_tip_in_image = false;
  /// Projection of the tool band's centre (on the wrist link's axis) and the fraction of
  /// samples of its camera-facing surface that are in the image and unoccluded. Unit: px.
  cv::Point2d tool_marker_px;
  double tool_marker_visibility = 0.0;
};

/// Ground truth of one rendered frame pair.
struct RenderTruth {
  /// The state's stamp and the frame index it was rendered as.
  Timestamp stamp{0};
  std::int64_t frame_index = 0;
  bool needle_present = false;
  Pose X_EN = Pose::Identity();
  /// Marker centres (centreline points at the bands' centres) in E. Unit: m.
  std::array<Vector3, kMarkerCount> p_E_markers{};
  bool instrument_present = false;
  /// Jaw tip T in E, the jaw angle (rad) and the tool band's centre (m): the middle of the
  /// wrist link, halfway between the wrist-pitch point and the jaw hinge (jaw length behind T
  /// along -z_T), both kinematic points, so the controller can predict it from the joints.
  Pose X_ET = Pose::Identity();
  double jaw_angle_rad = 0.0;
  Vector3 p_E_tool_marker = Vector3::Zero();
  bool grasper_present = false;
  Pose X_EG = Pose::Identity();
  /// Per eye, indexed by Eye.
  std::array<EyeTruth, 2> eyes{};
  const EyeTruth& eye(Eye e) const { return eyes[static_cast<std::size_t>(e)]; }
};

/// A calibration chessboard. Board frame B: origin at the first inner corner, x_B along the
/// `cols` direction, y_B along the `rows` direction, z_B = x_B x y_B; the corner (i, j) is at
/// (i * square, j * square, 0). The square touching the outer corner beyond (-1, -1) is dark.
struct ChessboardSpec {
  /// Inner corners along x_B and y_B (OpenCV's pattern size). Defaults 9 x 6.
  int cols = 9;
  int rows = 6;
  /// Side of a square. Unit: m. Default 0.003 (the paper's 3 mm calibration board).
  double square_m = 0.003;
  /// Width of the white border around the squares, in squares (findChessboardCorners needs a
  /// quiet zone). Default 1.
  double border_squares = 1.0;
  /// Reflectances of the dark and light squares (the border is light). Defaults 0.06, 0.85.
  double dark_albedo = 0.06;
  double light_albedo = 0.85;
  /// Grey level of the plain background behind the board, before vignetting. Default 70.
  double background_grey = 70.0;
};

/// Ground truth of a rendered calibration view.
struct ChessboardTruth {
  /// Corner (i, j) at index j * cols + i: in B (z = 0, for cv::calibrateCamera) and in E.
  std::vector<cv::Point3f> object_points;
  std::vector<Vector3> p_E_corners;
  /// Projections per eye (indexed by Eye), same order. Unit: px.
  std::array<std::vector<cv::Point2d>, 2> corners_px;
  /// True when every corner of that eye lies inside the image, at least 2 px from its edge.
  std::array<bool, 2> all_corners_in_image{false, false};
};

class StereoRenderer {
 public:
  /// Draws the scene of `scene` (needle, grasper and instrument geometry, the workspace boards
  /// and the camera pose X_WE) as seen through `rig` (the TRUE camera model; its image size is
  /// the output size). The noise and every random choice derive from `seed`. Renders the static
  /// background at once (tens of ms at 640x480). Throws std::invalid_argument for an invalid
  /// config.
  StereoRenderer(const SceneConfig& scene, StereoRig rig, RendererConfig config,
                 std::uint64_t seed);
  ~StereoRenderer();
  StereoRenderer(const StereoRenderer&) = delete;
  StereoRenderer& operator=(const StereoRenderer&) = delete;

  const StereoRig& rig() const;
  const RendererConfig& config() const;
  cv::Size image_size() const;

  /// Replaces the lighting/sensor/appearance settings or the camera; re-renders the cached
  /// background.
  void set_config(const RendererConfig& config);
  void set_rig(const StereoRig& rig);

  /// Renders `state` as frame `frame_index` (the frame index selects the noise pattern) into
  /// `left` and `right` (8-bit BGR; reallocated only when their size or type differ) and fills
  /// `truth`. With motion blur on, a frame whose index follows the last rendered one is blurred
  /// by the motion between their states; any other frame is rendered still. So the same
  /// sequence of calls gives identical images. Allocates only in the JPEG codec.
  void render(const RenderState& state, std::int64_t frame_index, cv::Mat& left, cv::Mat& right,
              RenderTruth& truth);

  /// Calibration mode: the chessboard at pose X_EB on a plain background, with this renderer's
  /// lighting, blur and noise (the workspace and the dynamic scene are not drawn).
  void render_chessboard(const ChessboardSpec& board, const Pose& X_EB, std::int64_t frame_index,
                         cv::Mat& left, cv::Mat& right, ChessboardTruth& truth);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Per-channel (BGR) gains of an image lit at colour temperature `light_k` by a camera
/// white-balanced for `balanced_k`: Planck's law at 460, 540 and 610 nm, the smallest gain 1.
/// Equal temperatures give [1, 1, 1]. Unit: K.
cv::Vec3d white_balance_gains(double light_k, double balanced_k);

/// The camera model of `rig` for another image size: focal lengths and principal points scale
/// with the width ratio; a different aspect ratio crops (or extends) the sensor about its
/// centre, as a camera's other video mode does. Distortion (in normalised coordinates) and the
/// extrinsics are unchanged. Returns `rig` itself for its own size.
StereoRig rig_for_resolution(const StereoRig& rig, cv::Size size);

}  // namespace needlepick::sim_world
