// Real inputs in the real-time pipeline: a camera from files tracks the needle the
// files show, a frozen camera and eyes out of sync are refused on the tracking thread exactly as
// the lock-step trial refuses them, and a real camera in front of the simulated robot cannot
// start a grasp.
#include <catch2/catch.hpp>
#include <chrono>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <thread>

#include "app/run_command.h"
#include "app/system_config.h"
#include "firmware_sim/backend/sim_robot_io.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/sim_camera.h"
#include "kinematics/psm_model.h"
#include "support/shipped_config.h"
#include "vision/stereo_rig.h"

using namespace needlepick;
using namespace std::chrono_literals;

namespace {

/// The shipped files `run` loads by default.
app::RunFiles shipped_run_files() {
  app::RunFiles files;
  files.config_dir = shipped_config_dir();
  return files;
}

bool wait_for(const std::function<bool()>& ok, std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (ok()) return true;
    std::this_thread::sleep_for(10ms);
  }
  return ok();
}

std::filesystem::path fresh_dir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("needlepick_camera_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

app::SystemConfig shipped_config() {
  app::SystemConfig cfg =
      app::load_system_config(app::default_system_config_path(shipped_config_dir()));
  cfg.control_fifo_priority = 0;
  return cfg;
}

/// Noise pairs at 25 Hz, scripted: pairs 0–14 are good, 15–24 repeat pair 14 with fresh stamps
/// (a frozen camera), 25–34 carry a right eye 15 ms behind the left (eyes out of sync), then
/// the source ends.
class ScriptedCamera final : public StereoSource {
 public:
  static constexpr int kGood = 15, kFrozen = 10, kSkewed = 10;
  explicit ScriptedCamera(cv::Size size) : size_(size) {}

  Result<StereoFrame> next(Timestamp now) override {
    if (exhausted()) return Status(StatusCode::kUnavailable, "scripted camera: end");
    const int k = index_++;
    StereoFrame f;
    f.seq = static_cast<std::uint64_t>(k);
    f.capture_stamp = now;
    f.left_index = f.right_index = k;
    f.left_source_stamp = f.right_source_stamp = 40ms * k;
    if (k < kGood || k >= kGood + kFrozen) {
      f.left.create(size_, CV_8UC3);
      f.right.create(size_, CV_8UC3);
      cv::randu(f.left, 0, 255);
      cv::randu(f.right, 0, 255);
      if (k == kGood - 1) {
        last_left_ = f.left.clone();
        last_right_ = f.right.clone();
      }
      if (k >= kGood + kFrozen) f.right_source_stamp -= 15ms;
    } else {
      f.left = last_left_.clone();
      f.right = last_right_.clone();
    }
    ++stats_.pairs_delivered;
    return f;
  }
  bool exhausted() const override { return index_ >= kGood + kFrozen + kSkewed; }
  cv::Size image_size() const override { return size_; }
  const StereoSourceStats& stats() const override { return stats_; }
  std::optional<Duration> frame_period() const override { return 40ms; }

 private:
  cv::Size size_;
  int index_ = 0;
  cv::Mat last_left_, last_right_;
  StereoSourceStats stats_;
};

}  // namespace

TEST_CASE("camera: run refuses a frozen camera and eyes out of sync as evaluate does",
          "[pipeline][threaded][camera]") {
  app::SystemConfig cfg = shipped_config();
  // The lock-step trial's re-pairing tolerance (5 ms): a 15 ms lag matches no left image. (With
  // the shipped 20 ms, half a frame, any lag of a 25 Hz camera pairs with some left image.)
  cfg.camera.max_skew_s = 0.005;
  pipeline::PipelineConfig pc;
  pc.auto_enable = false;
  auto camera = std::make_unique<ScriptedCamera>(cv::Size(cfg.image_width_px, cfg.image_height_px));
  std::unique_ptr<pipeline::RealtimeRunner> runner =
      app::make_pipeline(cfg, shipped_run_files(), pc, std::move(camera));
  runner->start();
  const bool ended = wait_for([&] { return runner->camera().exhausted; }, 30s);
  // Let the tracking and estimation threads finish the last frames.
  std::this_thread::sleep_for(300ms);
  const pipeline::FrameChecksSnapshot checks = runner->frame_checks();
  const pipeline::PerceptionSnapshot perception = runner->perception();
  const pipeline::PipelineTiming timing = runner->timing();
  runner->stop();
  REQUIRE(ended);
  INFO("checked " << checks.checked << ", frozen " << checks.refused_frozen << ", unpaired "
                  << checks.refused_unpaired << ", skew " << checks.refused_skew << ", queue drops "
                  << timing.frame_drops << ", last refusal " << checks.last_refusal.data());
  // Every pair is accounted for: tracked, refused, or dropped by a full queue (a loaded
  // machine).
  CHECK(checks.checked + checks.refused_frozen + checks.refused_unpaired + checks.refused_skew +
            checks.refused_format + timing.frame_drops ==
        ScriptedCamera::kGood + ScriptedCamera::kFrozen + ScriptedCamera::kSkewed);
  CHECK(checks.checked <= ScriptedCamera::kGood);
  CHECK(checks.refused_frozen + timing.frame_drops >= ScriptedCamera::kFrozen);
  CHECK(checks.refused_frozen >= ScriptedCamera::kFrozen / 2);
  CHECK(checks.refused_unpaired + checks.refused_skew >= ScriptedCamera::kSkewed / 2);
  CHECK(checks.refused_format == 0);
  // Perception's newest output is from the last good pair or before: nothing after it reached
  // the needle estimate.
  REQUIRE(perception.valid);
  CHECK(perception.output.seq < ScriptedCamera::kGood);
}

TEST_CASE("camera: run with recorded images tracks the needle they show",
          "[pipeline][threaded][camera]") {
  // The recording: the simulated endoscope's frames of a needle held by the assistant, as
  // PNG files, with the true needle pose of each frame.
  app::SystemConfig cfg = shipped_config();
  const cv::Size size(cfg.image_width_px, cfg.image_height_px);
  const auto dir = fresh_dir("images");
  std::filesystem::create_directories(dir / "left");
  std::filesystem::create_directories(dir / "right");
  const sim_world::SyntheticSourceConfig render = sim_world::load_synthetic_source_config(
      sim_world::default_renderer_config_path(shipped_config_dir()), shipped_config_dir());
  const StereoRig true_rig =
      sim_world::rig_for_resolution(StereoRig::load(render.camera_calibration), size);
  sim_world::SimCamera recorder(
      sim_world::load_scene_config(sim_world::default_scene_config_path(shipped_config_dir())),
      true_rig, render, 7);
  {
    // The instrument where the simulated arm starts (out of the needle's way).
    SimRobotIoConfig sim_cfg;
    sim_cfg.config_file = default_firmware_sim_config_path(shipped_config_dir());
    const std::unique_ptr<sim_backend::SimRobotIo> arm =
        sim_backend::make_sim_robot_io(sim_cfg, shipped_config_dir());
    recorder.feed_instrument(sim_world::instrument_state(
        arm->arm().model(), arm->arm().true_joints(), arm->arm().true_jaw_rad()));
  }
  constexpr int kFrames = 30;
  std::vector<Pose> truth_X_EN;
  for (int k = 0; k < kFrames; ++k) {
    Result<StereoFrame> f = recorder.next(40ms * k);
    REQUIRE(f.is_ok());
    char name[32];
    std::snprintf(name, sizeof name, "%04d.png", k);
    REQUIRE(cv::imwrite((dir / "left" / name).string(), f->left));
    REQUIRE(cv::imwrite((dir / "right" / name).string(), f->right));
    truth_X_EN.push_back(recorder.scene().X_EN());
  }

  cfg.camera.source = "images";
  cfg.camera.left = (dir / "left" / "*.png").string();
  cfg.camera.right = (dir / "right" / "*.png").string();
  cfg.camera.frame_rate_hz = 25.0;
  pipeline::PipelineConfig pc;
  pc.auto_enable = false;
  std::unique_ptr<pipeline::RealtimeRunner> runner =
      app::make_pipeline(cfg, shipped_run_files(), pc);
  runner->start();
  // Judged once the tracker has had a third of the recording to lock on.
  std::vector<std::pair<std::uint64_t, NeedleEstimate>> seen;
  const bool ended = wait_for(
      [&] {
        const pipeline::PerceptionSnapshot& p = runner->perception();
        if (p.valid && (seen.empty() || seen.back().first != p.output.seq)) {
          seen.emplace_back(p.output.seq, p.output.needle);
        }
        return runner->camera().exhausted;
      },
      30s);
  std::this_thread::sleep_for(200ms);

  // A real camera in front of the simulated robot: no grasp (same refusal over the API, −32003).
  REQUIRE(runner->post({1, pipeline::CommandKind::kStartGrasp}));
  std::optional<pipeline::CommandReply> reply;
  REQUIRE(wait_for([&] { return (reply = runner->poll_reply()).has_value(); }, 5s));
  const pipeline::CameraSnapshot camera = runner->camera();
  const pipeline::FrameChecksSnapshot checks = runner->frame_checks();
  runner->stop();
  REQUIRE(ended);
  CHECK(reply->status.code() == StatusCode::kUnsafe);
  CHECK_THAT(reply->status.message(), Catch::Contains("camera and robot are not the same world") &&
                                          Catch::Contains("camera.with_sim_robot"));
  CHECK(camera.pairs == kFrames);
  CHECK(checks.refused_frozen + checks.refused_unpaired + checks.refused_skew == 0);

  int judged = 0, tracked = 0;
  double worst_m = 0.0, worst_normal_rad = 0.0;
  for (const auto& [seq, needle] : seen) {
    if (seq < kFrames / 3 || seq >= static_cast<std::uint64_t>(kFrames)) continue;
    ++judged;
    if (needle.state != NeedleTrackState::kTracked) continue;
    ++tracked;
    const Pose& truth = truth_X_EN[seq];
    worst_m = std::max(worst_m, (needle.X_EN.translation() - truth.translation()).norm());
    worst_normal_rad =
        std::max(worst_normal_rad,
                 std::acos(std::clamp(
                     std::abs(needle.X_EN.linear().col(2).dot(truth.linear().col(2))), 0.0, 1.0)));
  }
  INFO("judged " << judged << ", tracked " << tracked << ", worst centre error " << worst_m * 1e3
                 << " mm, worst normal error " << worst_normal_rad << " rad");
  REQUIRE(judged >= 5);
  CHECK(tracked == judged);
  // The calibration the controller believes differs from the true camera by a simulated
  // calibration's error (docs/calibration.md): millimetres, not centimetres.
  CHECK(worst_m < 0.001);
  CHECK(worst_normal_rad < 0.1);
  std::filesystem::remove_all(dir);
}
