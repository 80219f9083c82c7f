#include "bench/tracking_bench.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>
#include <ostream>
#include <stdexcept>

#include "app/data_paths.h"
#include "bench/default_path.h"
#include "bench/occlusion_script.h"
#include "bench/tracking_score.h"
#include "core/frames.h"
#include "core/time.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "kinematics/psm_kinematics_config.h"
#include "kinematics/psm_model.h"
#include "vision/needle_model.h"
#include "vision/perception.h"
#include "vision/stereo_rig.h"
#include "vision/vision_config.h"

namespace needlepick::bench {
namespace {

using sim_world::RenderTruth;
using SteadyTime = std::chrono::steady_clock;

constexpr double kFrameRate_hz = 25.0;
const Duration kFramePeriod = std::chrono::milliseconds(40);

double seconds_between(SteadyTime::time_point a, SteadyTime::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

/// One line of --frames-out: for each marker (tip, middle, tail) whether it is hidden, its
/// visibility in each eye, the measured error (null when not measured) and the error of the
/// position implied by the needle pose (null when lost); errors in mm.
nlohmann::json frame_record(const FrameTruth& ft, const RenderTruth& truth,
                            const NeedleModel& model, const PerceptionOutput& out) {
  nlohmann::json markers = nlohmann::json::array();
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    const Marker3d& m = out.markers_E[i];
    const StereoMarkerObservation& o = out.observation.markers[i];
    nlohmann::json j = {
        {"hidden", ft.hidden[i]},
        {"visibility",
         {truth.eye(Eye::kLeft).marker_visibility[i], truth.eye(Eye::kRight).marker_visibility[i]}},
        {"found", {o.left.found, o.right.found}},
        {"truncated", {o.left.truncated, o.right.truncated}},
        {"length_px", {o.left.length_px, o.right.length_px}},
        {"measured_mm", nullptr},
        {"implied_mm", nullptr}};
    if (m.valid) j["measured_mm"] = (m.p_E - ft.p_E_markers[i]).norm() * 1e3;
    if (out.needle.state != NeedleTrackState::kLost) {
      j["implied_mm"] =
          (out.needle.X_EN * model.marker_N(kAllMarkers[i]) - ft.p_E_markers[i]).norm() * 1e3;
    }
    markers.push_back(j);
  }
  const double c =
      std::clamp(out.needle.X_EN.linear().col(2).dot(ft.X_EN.linear().col(2)), -1.0, 1.0);
  // How obliquely the camera sees the needle: the angle between its plane's normal and the line
  // of sight to its origin (0: face-on, where a tilt shows only as depth).
  const Vector3 n_E = ft.X_EN.linear().col(2);
  const Vector3 sight_E = ft.X_EN.translation().normalized();
  const double view_deg =
      std::acos(std::min(1.0, std::abs(n_E.dot(sight_E)))) * 180.0 / std::numbers::pi;
  return {{"frame", ft.index},
          {"needle", needle_track_state_name(out.needle.state)},
          {"markers_used", out.needle.markers_used},
          {"wire_points", out.needle.wire_points_used},
          {"view_deg", view_deg},
          {"search", static_cast<int>(out.observation.mode)},
          {"outlier", out.needle.outlier},
          {"normal_error_deg", std::acos(c) * 180.0 / std::numbers::pi},
          {"markers", markers}};
}

/// Smallest side of a peer's initial box at 640 px width: the option, else the peer's default.
double peer_box_px(const BenchTrackingOptions& options, const std::string& peer) {
  if (options.peer_box_px > 0.0) return options.peer_box_px;
  return default_peer_box_px(peer);
}

/// Sets OpenCV's worker threads for the run and restores them afterwards.
class OpenCvThreads {
 public:
  explicit OpenCvThreads(int threads) : previous_(cv::getNumThreads()) {
    cv::setNumThreads(threads);
  }
  ~OpenCvThreads() { cv::setNumThreads(previous_); }
  OpenCvThreads(const OpenCvThreads&) = delete;
  OpenCvThreads& operator=(const OpenCvThreads&) = delete;

 private:
  int previous_;
};

}  // namespace

void validate(const BenchTrackingOptions& o) {
  if (o.frames < 2 || o.frames > 100000) {
    throw std::invalid_argument("frames must be in [2, 100000], got " + std::to_string(o.frames));
  }
  if (o.resolution.width < 160 || o.resolution.height < 120 || o.resolution.width > 1920 ||
      o.resolution.height > 1080) {
    throw std::invalid_argument("resolution must be from 160x120 up to 1920x1080, got " +
                                std::to_string(o.resolution.width) + "x" +
                                std::to_string(o.resolution.height));
  }
  if (o.threads < 1 || o.threads > 64) {
    throw std::invalid_argument("threads must be in [1, 64], got " + std::to_string(o.threads));
  }
  if (!(o.peer_box_px == 0.0 || (o.peer_box_px >= 4.0 && o.peer_box_px <= 200.0))) {
    throw std::invalid_argument("peer-box-px must be 0 (per-tracker default) or in [4, 200]");
  }
  for (std::size_t i = 0; i < o.peers.size(); ++i) {
    const std::string& p = o.peers[i];
    if (std::find(std::begin(kPeerNames), std::end(kPeerNames), p) == std::end(kPeerNames)) {
      throw std::invalid_argument("peers: unknown tracker '" + p + "' (known: csrt, kcf)");
    }
    if (std::find(o.peers.begin(), o.peers.begin() + static_cast<long>(i), p) !=
        o.peers.begin() + static_cast<long>(i)) {
      throw std::invalid_argument("peers: '" + p + "' given twice");
    }
  }
}

nlohmann::json run_tracking_benchmark(const BenchTrackingOptions& options) {
  validate(options);
  const auto wall_start = SteadyTime::now();
  const OpenCvThreads threads(options.threads);

  // Configuration: the simulated scene, the TRUE camera (shared by renderer and trackers: the
  // calibration error budget is the calibration's subject (docs/calibration.md), not this
  // benchmark's), perception settings.
  const std::filesystem::path& config_dir = app::data_paths().config;
  sim_world::SceneConfig scene_config = sim_world::load_scene_config(
      or_default(options.scene_config, sim_world::default_scene_config_path(config_dir)));
  if (options.start_in_motion) scene_config.assistant.waypoints.initial_hold_s = 0.0;
  // The instrument only passes in front of the needle; it must never take it over.
  scene_config.grasper.releases_on_psm_grasp = false;
  const sim_world::SyntheticSourceConfig source_config = sim_world::load_synthetic_source_config(
      or_default(options.renderer_config, sim_world::default_renderer_config_path(config_dir)),
      config_dir);
  const std::filesystem::path camera_path =
      or_default(options.camera_calibration, source_config.camera_calibration);
  const StereoRig rig =
      sim_world::rig_for_resolution(StereoRig::load(camera_path), options.resolution);
  const VisionConfig vision_config =
      load_vision_config(or_default(options.vision_config, default_vision_config_path(config_dir)));
  const PsmModel psm(load_psm_kinematics(
      or_default(options.psm_kinematics, default_psm_kinematics_path(config_dir))));
  const NeedleModel needle_model(vision_config.needle);

  sim_world::Scene scene(scene_config, options.seed);
  sim_world::StereoRenderer renderer(scene_config, rig, source_config.renderer,
                                     options.seed * 0x9e3779b97f4a7c15ULL + 1);
  const double duration_s = options.frames / kFrameRate_hz;
  const OcclusionScript script(options.occlusion, options.seed, duration_s);
  const Pose X_ER = scene.X_RE().inverse();
  const Vector3 p_E_rcm = X_ER.translation();
  const Vector3 up_E = scene.X_WE().linear().transpose() * Vector3::UnitZ();

  Perception ours(rig, vision_config);
  std::vector<PeerTracker> peers;
  peers.reserve(options.peers.size());
  for (const std::string& name : options.peers) {
    peers.emplace_back(name, rig, needle_model, vision_config);
  }

  MethodScore ours_score;
  std::vector<MethodScore> peer_scores(peers.size());
  // Indexed by TrackerMode.
  std::array<std::size_t, 4> mode_counts{};
  std::vector<double> render_s, peer_init_s;
  std::array<std::size_t, kMarkerCount + 1> frames_by_hidden{};
  std::array<std::size_t, kMarkerCount> hidden_frames{};
  std::size_t partly_hidden_marker_frames = 0;
  std::size_t occluded_frames = 0;
  std::size_t clamped_instrument_frames = 0;

  std::ofstream frames_out;
  if (!options.frames_out.empty()) {
    frames_out.open(options.frames_out);
    if (!frames_out) {
      throw std::invalid_argument("frames-out: cannot write '" + options.frames_out.string() + "'");
    }
  }

  cv::Mat left, right;
  RenderTruth truth;
  Markers3d peer_markers;
  NeedleEstimate peer_needle;
  const std::int64_t progress_every = std::max<std::int64_t>(1, options.frames / 10);
  for (std::int64_t k = 0; k < options.frames; ++k) {
    // The scene at this frame's time, the instrument per the script, one render.
    const Timestamp stamp = kFramePeriod * k;
    const double t_s = to_seconds(stamp);
    scene.step(stamp);
    const Vector3 p_E_wrist = script.wrist_E(t_s, scene.marker_centres_E(), up_E, p_E_rcm);
    JointPositions q;
    if (!instrument_joints(psm, scene.X_RE() * p_E_wrist, q)) ++clamped_instrument_frames;
    scene.set_instrument(sim_world::instrument_state(psm, q, 0.0));
    const auto r0 = SteadyTime::now();
    renderer.render(sim_world::render_state(scene), k, left, right, truth);
    render_s.push_back(seconds_between(r0, SteadyTime::now()));

    StereoFrame frame;
    frame.left = left;
    frame.right = right;
    frame.capture_stamp = stamp;
    frame.seq = static_cast<std::uint64_t>(k);
    frame.left_source_stamp = frame.right_source_stamp = stamp;
    frame.left_index = frame.right_index = k;

    // Ours: the whole Perception step (detection/tracking, triangulation, pose), timed alone.
    // Stamps are simulated time so that its filters see the true 40 ms frame period; its
    // latency is the wall time of the step (the frame is handed over when the step starts).
    const auto o0 = SteadyTime::now();
    const Result<PerceptionOutput> out = ours.step(frame, stamp);
    const double ours_s = seconds_between(o0, SteadyTime::now());
    if (!out) throw std::runtime_error("perception: " + out.status().message());

    if (k == 0) {
      // Frame 0 initialises the peers from ground truth; it is not scored for anyone.
      for (PeerTracker& p : peers) {
        const PeerTracker::Boxes boxes =
            initial_boxes(rig, needle_model, truth, peer_box_px(options, p.name()));
        const auto i0 = SteadyTime::now();
        p.initialise(left, right, boxes);
        peer_init_s.push_back(seconds_between(i0, SteadyTime::now()));
      }
      continue;
    }

    const FrameTruth ft = frame_truth(truth);
    ours_score.add(ft, needle_model, out->markers_E, out->needle, ours_s);
    ++mode_counts[static_cast<std::size_t>(out->observation.mode)];
    if (frames_out.is_open()) {
      frames_out << frame_record(ft, truth, needle_model, *out).dump() << '\n';
    }
    for (std::size_t i = 0; i < peers.size(); ++i) {
      const auto p0 = SteadyTime::now();
      peers[i].step(left, right, stamp, peer_markers, peer_needle);
      const double peer_s = seconds_between(p0, SteadyTime::now());
      peer_scores[i].add(ft, needle_model, peer_markers, peer_needle, peer_s);
    }

    std::size_t hidden = 0;
    for (std::size_t i = 0; i < kMarkerCount; ++i) {
      if (ft.hidden[i]) ++hidden_frames[i];
      if (ft.partly_hidden[i]) ++partly_hidden_marker_frames;
      hidden += ft.hidden[i] ? 1 : 0;
    }
    ++frames_by_hidden[hidden];
    if (ft.any_hidden) ++occluded_frames;

    if (options.progress != nullptr && (k % progress_every == 0 || k + 1 == options.frames)) {
      *options.progress << "bench tracking: frame " << k + 1 << "/" << options.frames
                        << ", hidden markers " << hidden << ", ours " << ours_s * 1e3 << " ms\n";
    }
  }

  nlohmann::json ours_json = ours_score.report();
  ours_json["search_modes"] = {
      {"full_search", mode_counts[static_cast<std::size_t>(TrackerMode::kFullSearch)]},
      {"windowed", mode_counts[static_cast<std::size_t>(TrackerMode::kTracking)]},
      {"window_recovery", mode_counts[static_cast<std::size_t>(TrackerMode::kWindowSearch)]},
      {"idle", mode_counts[static_cast<std::size_t>(TrackerMode::kIdle)]}};
  nlohmann::json peers_json = nlohmann::json::object();
  nlohmann::json ratios = nlohmann::json::object();
  for (std::size_t i = 0; i < peers.size(); ++i) {
    nlohmann::json j = peer_scores[i].report();
    j["init_ms"] = peer_init_s[i] * 1e3;
    j["initial_box_min_side_px"] =
        peer_box_px(options, peers[i].name()) * options.resolution.width / 640.0;
    peers_json[peers[i].name()] = j;
    const double peer_rate = peer_scores[i].pairs_per_s();
    ratios["ours_over_" + peers[i].name()] = peer_rate > 0.0
                                                 ? ours_score.pairs_per_s() / peer_rate
                                                 : std::numeric_limits<double>::quiet_NaN();
  }
  nlohmann::json hidden_json = nlohmann::json::object();
  for (MarkerId id : kAllMarkers)
    hidden_json[std::string(marker_name(id))] = hidden_frames[index_of(id)];

  const std::size_t evaluated = static_cast<std::size_t>(options.frames - 1);
  return {{"frames", options.frames},
          {"resolution", {options.resolution.width, options.resolution.height}},
          {"seed", options.seed},
          {"opencv_threads", options.threads},
          {"evaluated_frames", evaluated},
          {"ours", ours_json},
          {"peers", peers_json},
          {"speed_ratio", ratios},
          {"occlusion",
           {{"enabled", options.occlusion},
            {"episodes", script.episodes_started_before(duration_s)},
            {"schedule", script.schedule_json(duration_s)},
            {"approach_side", script.side() > 0.0 ? "+lateral" : "-lateral"},
            {"frames_with_occlusion", occluded_frames},
            {"occluded_fraction", fraction(occluded_frames, evaluated)},
            {"frames_by_hidden_markers", frames_by_hidden},
            {"hidden_marker_frames", hidden_json},
            {"partly_hidden_marker_frames", partly_hidden_marker_frames},
            {"hidden_below_visibility", kHiddenBelowVisibility},
            {"instrument_clamped_frames", clamped_instrument_frames}}},
          {"render_ms", summary(render_s, 1e3)},
          {"camera",
           {{"calibration", camera_path.string()},
            {"fx_px", rig.K1()(0, 0)},
            {"baseline_m", rig.baseline_m()}}},
          {"correct_within_mm", kCorrectWithin_m * 1e3},
          {"wall_time_s", seconds_between(wall_start, SteadyTime::now())}};
}

}  // namespace needlepick::bench