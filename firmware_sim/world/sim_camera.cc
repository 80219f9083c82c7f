#include "firmware_sim/world/sim_camera.h"

#include <string>
#include <utility>

#include "core/config.h"
#include "firmware_sim/world/stereo_renderer.h"

namespace needlepick::sim_world {

SimCamera::SimCamera(SceneConfig scene, const StereoRig& rig, const SyntheticSourceConfig& camera,
                     std::uint64_t seed)
    : scene_config_(std::move(scene)),
      rig_(rig),
      camera_(camera),
      seed_(seed),
      period_(from_seconds(1.0 / camera.frame_rate_hz)) {
  // The rig is already at the delivered size: the source must not rescale it again.
  camera_.width_px = rig_.image_size().width;
  camera_.height_px = rig_.image_size().height;
  make_scene(Timestamp{0});
  planes_R_ = board_corners(scene_->planes_R());
}

SimCamera::~SimCamera() = default;

void SimCamera::make_scene(Timestamp now) {
  // The fault counters of the scene's source are kept across scenes.
  if (source_) {
    const CameraFaultStats& f = source_->fault_stats();
    base_faults_.dropped += f.dropped;
    base_faults_.frozen += f.frozen;
    base_faults_.desynced += f.desynced;
    const StereoSourceStats& s = source_->stats();
    base_stats_.pairs_delivered += s.pairs_delivered;
    base_stats_.unpaired += s.unpaired;
    base_stats_.out_of_sync += s.out_of_sync;
    base_stats_.bad_frames += s.bad_frames;
    // Frames of the new scene continue the old one's indices and stamps (a stereo re-pairing
    // downstream never sees time run backwards).
    index_offset_ += source_->frames();
  }
  source_.reset();
  scene_ = std::make_unique<Scene>(scene_config_, seed_ + resets_);
  if (have_instrument_) scene_->set_instrument(instrument_now_);
  source_ = std::make_unique<SyntheticStereoSource>(*scene_, rig_, camera_, seed_ + resets_);
  epoch_ = now;
}

Result<StereoFrame> SimCamera::next(Timestamp now) {
  if (!started_) {
    started_ = true;
    epoch_ = now;
  }
  if (reset_.exchange(false, std::memory_order_acq_rel)) {
    ++resets_;
    make_scene(now);
  }
  if (instrument_.read_if_new(instrument_now_)) {
    have_instrument_ = true;
    scene_->set_instrument(instrument_now_);
  }
  // The scene's own clock starts at its creation (its scripts are written from t = 0).
  (void)scene_->step(now - epoch_);
  Result<StereoFrame> frame = source_->next(now);
  const StereoSourceStats& s = source_->stats();
  stats_.pairs_delivered = base_stats_.pairs_delivered + s.pairs_delivered;
  stats_.unpaired = base_stats_.unpaired + s.unpaired;
  stats_.out_of_sync = base_stats_.out_of_sync + s.out_of_sync;
  stats_.bad_frames = base_stats_.bad_frames + s.bad_frames;
  const CameraFaultStats& f = source_->fault_stats();
  fault_stats_.dropped = base_faults_.dropped + f.dropped;
  fault_stats_.frozen = base_faults_.frozen + f.frozen;
  fault_stats_.desynced = base_faults_.desynced + f.desynced;
  if (frame) {
    StereoFrame& out = frame.value();
    out.seq = next_seq_++;
    out.left_index += index_offset_;
    out.right_index += index_offset_;
    out.left_source_stamp += period_ * index_offset_;
    out.right_source_stamp += period_ * index_offset_;
  }
  return frame;
}

std::unique_ptr<SimCamera> make_sim_camera(const SimSourceOptions& options) {
  const SyntheticSourceConfig camera =
      load_synthetic_source_config(options.renderer_file, options.config_dir);
  // The endoscope delivers the calibrated image size; a camera file asking for another one is a
  // mismatch, never silently overridden.
  if ((camera.width_px != 0 || camera.height_px != 0) &&
      (camera.width_px != options.width_px || camera.height_px != options.height_px)) {
    throw ConfigError(options.renderer_file.string(), "/resolution_px",
                      std::to_string(camera.width_px) + "x" + std::to_string(camera.height_px) +
                          " does not match the calibration's image size " +
                          std::to_string(options.width_px) + "x" +
                          std::to_string(options.height_px) + " (" + options.size_origin + ")");
  }
  const StereoRig true_rig = rig_for_resolution(StereoRig::load(camera.camera_calibration),
                                                cv::Size(options.width_px, options.height_px));
  return std::make_unique<SimCamera>(load_scene_config(options.scene_file), true_rig, camera,
                                     options.seed);
}

void register_sim_camera() {
  register_stereo_source_kind("sim", [](const StereoSourceConfig& config) {
    return std::unique_ptr<StereoSource>(make_sim_camera(config.sim));
  });
}

}  // namespace needlepick::sim_world
