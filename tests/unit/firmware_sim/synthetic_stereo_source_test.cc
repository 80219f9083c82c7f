#include "firmware_sim/world/synthetic_stereo_source.h"

#include <catch2/catch.hpp>
#include <chrono>
#include <set>

#include "render_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using namespace needlepick::sim_world::testing;
using namespace std::chrono_literals;

namespace {

SyntheticSourceConfig source_config() {
  SyntheticSourceConfig c;
  c.camera_calibration = default_camera_calibration_path(shipped_config_dir());
  c.renderer = clean_config();
  c.renderer.sensor.noise_std = 2.0;  // so that every frame's pixels differ
  return c;
}

SceneConfig moving_scene_config() {
  SceneConfig c;  // the default waypoint script with tremor: the needle moves every frame
  return c;
}

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && cv::norm(a, b, cv::NORM_INF) == 0.0;
}

}  // namespace

TEST_CASE("Synthetic source stamps, indexes and renders the current scene",
          "[firmware_sim][synthetic_source]") {
  Scene scene(moving_scene_config(), 2);
  SyntheticStereoSource source(scene, shipped_rig(), source_config(), 4);
  CHECK(source.image_size() == cv::Size(640, 480));
  CHECK(source.frame_period() == 40ms);
  CHECK_FALSE(source.exhausted());
  Pose previous = Pose::Identity();
  for (int k = 0; k < 5; ++k) {
    const Timestamp now = Timestamp{std::chrono::milliseconds(1000 + 40 * k)};
    scene.step(now);
    scene.set_instrument(InstrumentState{});
    auto frame = source.next(now + 3ms);
    REQUIRE(frame.is_ok());
    CHECK(frame->seq == static_cast<std::uint64_t>(k));
    CHECK(frame->left_index == k);
    CHECK(frame->right_index == k);
    CHECK(frame->capture_stamp == now + 3ms);
    CHECK(frame->left_source_stamp == std::chrono::milliseconds(40 * k));
    CHECK(frame->right_source_stamp == frame->left_source_stamp);
    CHECK(frame->left.size() == cv::Size(640, 480));
    // Ground truth is the scene's, at the scene's time.
    const RenderTruth& truth = source.last_truth();
    CHECK(truth.stamp == now);
    CHECK(truth.frame_index == k);
    CHECK(truth.X_EN.isApprox(scene.X_EN(), 1e-12));
    CHECK_FALSE(truth.X_EN.isApprox(previous, 1e-9));
    previous = truth.X_EN;
  }
  CHECK(source.stats().pairs_delivered == 5U);
  CHECK(source.frames() == 5);
}

TEST_CASE("Synthetic source reuses released buffers and never touches held frames",
          "[firmware_sim][synthetic_source]") {
  Scene scene(moving_scene_config(), 2);
  SyntheticStereoSource source(scene, shipped_rig(), source_config(), 4);
  auto held = source.next(Timestamp{0});
  REQUIRE(held.is_ok());
  const cv::Mat copy = held->left.clone();
  std::set<const uchar*> buffers;
  for (int k = 1; k < 20; ++k) {
    scene.step(Timestamp{std::chrono::milliseconds(40 * k)});
    auto frame = source.next(Timestamp{std::chrono::milliseconds(40 * k)});
    REQUIRE(frame.is_ok());
    CHECK(frame->left.data != held->left.data);
    buffers.insert(frame->left.data);
    buffers.insert(frame->right.data);
  }
  CHECK(same_pixels(held->left, copy));
  // The held pair, the freeze reference and the frame in flight: a handful, not twenty.
  CHECK(buffers.size() <= 4U);
}

TEST_CASE("Synthetic source drops frames when told to", "[firmware_sim][synthetic_source]") {
  Scene scene(moving_scene_config(), 2);
  SyntheticSourceConfig config = source_config();
  SECTION("always") {
    config.faults.drop_probability = 1.0;
    SyntheticStereoSource source(scene, shipped_rig(), config, 4);
    for (int k = 0; k < 3; ++k) {
      CHECK(source.next(Timestamp{0}).status().code() == StatusCode::kTimeout);
    }
    CHECK(source.fault_stats().dropped == 3U);
    CHECK(source.stats().pairs_delivered == 0U);
  }
  SECTION("at random, the same way for the same seed, with index gaps") {
    config.faults.drop_probability = 0.3;
    config.renderer.quality.supersampling = 1;
    SyntheticStereoSource a(scene, shipped_rig(), config, 9);
    SyntheticStereoSource b(scene, shipped_rig(), config, 9);
    std::vector<std::int64_t> delivered_a;
    std::vector<std::int64_t> delivered_b;
    for (int k = 0; k < 60; ++k) {
      auto fa = a.next(Timestamp{0});
      auto fb = b.next(Timestamp{0});
      if (fa.is_ok()) delivered_a.push_back(fa->left_index);
      if (fb.is_ok()) delivered_b.push_back(fb->left_index);
      if (fa.is_ok()) CHECK(fa->seq + 1 == a.stats().pairs_delivered);
    }
    CHECK(delivered_a == delivered_b);
    CHECK(a.fault_stats().dropped + delivered_a.size() == 60U);
    CHECK(a.fault_stats().dropped >= 8U);
    CHECK(a.fault_stats().dropped <= 30U);
  }
}

TEST_CASE("A frozen synthetic camera repeats its last image with fresh stamps",
          "[firmware_sim][synthetic_source]") {
  Scene scene(moving_scene_config(), 2);
  SyntheticSourceConfig config = source_config();
  config.faults.freeze_probability = 1.0;
  config.faults.freeze_frames = 3;
  SyntheticStereoSource source(scene, shipped_rig(), config, 4);
  auto first = source.next(Timestamp{0});
  REQUIRE(first.is_ok());
  const std::int64_t first_truth_index = source.last_truth().frame_index;
  for (int k = 1; k <= 4; ++k) {
    scene.step(Timestamp{std::chrono::milliseconds(40 * k)});
    auto frame = source.next(Timestamp{std::chrono::milliseconds(40 * k)});
    REQUIRE(frame.is_ok());
    CHECK(same_pixels(frame->left, first->left));
    CHECK(same_pixels(frame->right, first->right));
    CHECK(frame->left.data != first->left.data);
    CHECK(frame->seq == static_cast<std::uint64_t>(k));
    CHECK(frame->left_index == k);
    // The truth still describes the (old) pixels.
    CHECK(source.last_truth().frame_index == first_truth_index);
  }
  CHECK(source.fault_stats().frozen == 4U);
}

TEST_CASE("A lagging right eye is refused or, when silent, delivered with forged indices",
          "[firmware_sim][synthetic_source]") {
  SyntheticSourceConfig config = source_config();
  config.faults.desync_probability = 1.0;
  config.faults.desync_frames = 1000;
  config.faults.desync_lag_frames = 2;

  SECTION("reported") {
    Scene scene(moving_scene_config(), 2);
    SyntheticStereoSource source(scene, shipped_rig(), config, 4);
    for (int k = 0; k < 6; ++k) {
      CHECK(source.next(Timestamp{0}).status().code() == StatusCode::kStale);
    }
    CHECK(source.stats().unpaired == 2U);
    CHECK(source.stats().out_of_sync == 4U);
    CHECK(source.stats().pairs_delivered == 0U);
    CHECK(source.fault_stats().desynced == 6U);
  }
  SECTION("silent") {
    config.faults.desync_silent = true;
    Scene scene(moving_scene_config(), 2);
    Scene reference_scene(moving_scene_config(), 2);
    SyntheticStereoSource source(scene, shipped_rig(), config, 4);
    SyntheticStereoSource reference(reference_scene, shipped_rig(), source_config(), 4);
    std::vector<cv::Mat> reference_right;
    for (int k = 0; k < 6; ++k) {
      const Timestamp now{std::chrono::milliseconds(40 * k)};
      scene.step(now);
      reference_scene.step(now);
      auto ref = reference.next(now);
      REQUIRE(ref.is_ok());
      reference_right.push_back(ref->right);
      auto frame = source.next(now);
      if (k < 2) {
        CHECK(frame.status().code() == StatusCode::kStale);
        continue;
      }
      REQUIRE(frame.is_ok());
      CHECK(frame->left_index == k);
      CHECK(frame->right_index == k);
      CHECK(same_pixels(frame->left, ref->left));
      CHECK(same_pixels(frame->right, reference_right[static_cast<std::size_t>(k - 2)]));
      CHECK(source.last_truth().frame_index == k);
      CHECK(source.last_right_truth().frame_index == k - 2);
    }
  }
}

TEST_CASE("The synthetic kind plugs into make_stereo_source", "[firmware_sim][synthetic_source]") {
  Scene scene(moving_scene_config(), 2);
  StereoSourceConfig config;
  config.kind = "synthetic";
  StereoSourceMakers makers;
  makers["synthetic"] = synthetic_source_maker(scene, source_config(), 1);
  const std::unique_ptr<StereoSource> source = make_stereo_source(config, makers);
  REQUIRE(source != nullptr);
  CHECK(source->image_size() == cv::Size(640, 480));
  CHECK(source->next(Timestamp{0}).is_ok());
}
