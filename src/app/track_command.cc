#include "app/track_command.h"

#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "app/data_paths.h"
#include "core/config.h"
#include "core/statistics.h"
#include "vision/mcap_stereo_source.h"
#include "vision/perception.h"
#include "vision/stereo_rig.h"
#include "vision/stereo_source.h"
#include "vision/vision_config.h"

namespace needlepick::app {
namespace {

bool is_glob(const std::string& s) { return s.find_first_of("*?[") != std::string::npos; }

nlohmann::json vec(const Vector3& v) { return {v.x(), v.y(), v.z()}; }

nlohmann::json pose_rows(const Pose& X) {
  nlohmann::json rows = nlohmann::json::array();
  const Eigen::Matrix4d m = X.matrix();
  for (int r = 0; r < 4; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  return rows;
}

/// The needle fields of vision.json, alone in a file (no header).
NeedleModelConfig load_needle_file(const std::filesystem::path& path) {
  const nlohmann::json doc = load_json_file(path);
  if (!doc.is_object()) throw ConfigError(path.string(), "", "must be a JSON object");
  return parse_needle_config(ConfigReader(doc, path.string()));
}

std::unique_ptr<StereoSource> open_source(const std::string& left, const std::string& right,
                                          double frame_rate_hz, cv::Size size) {
  StereoSourceConfig sc;
  if (is_glob(left) != is_glob(right)) {
    throw usage_error("--left and --right must both be globs or both be video files");
  }
  if (is_glob(left)) {
    sc.kind = "image_sequence";
    sc.image_sequence.left_glob = left;
    sc.image_sequence.right_glob = right;
    sc.image_sequence.frame_rate_hz = frame_rate_hz;
    sc.image_sequence.width_px = size.width;
    sc.image_sequence.height_px = size.height;
  } else {
    sc.kind = "video";
    sc.video.left = left;
    sc.video.right = right;
    sc.video.width_px = size.width;
    sc.video.height_px = size.height;
    sc.video.frame_rate_hz = frame_rate_hz;
    sc.video.max_skew_s = 0.5 / frame_rate_hz;
  }
  try {
    return make_stereo_source(sc);
  } catch (const std::invalid_argument& e) {
    throw usage_error(e.what());
  } catch (const std::runtime_error& e) {
    throw CliError("camera", e.what(), 1);
  }
}

/// A recording's image channels, read as fast as perception takes them.
std::unique_ptr<StereoSource> open_recording(const std::string& file, cv::Size size) {
  StereoSourceConfig sc;
  sc.kind = "mcap";
  sc.mcap.file = file;
  sc.mcap.speed = "full";
  sc.mcap.width_px = size.width;
  sc.mcap.height_px = size.height;
  try {
    return make_stereo_source(sc);
  } catch (const std::invalid_argument& e) {
    throw usage_error(e.what());
  } catch (const std::runtime_error& e) {
    throw CliError("camera", e.what(), 1);
  }
}

nlohmann::json track(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"left", "right", "mcap", "stereo", "needle", "vision", "out",
                             "max-frames", "frame-rate"});
  const bool from_recording = args.has("mcap");
  if (from_recording && (args.has("left") || args.has("right"))) {
    throw usage_error("--mcap and --left/--right are exclusive: give a recording or two eyes");
  }
  if (from_recording && args.has("frame-rate")) {
    throw usage_error("--frame-rate is for --left/--right: a recording carries its own stamps");
  }
  const StereoRig rig = StereoRig::load(args.required("stereo"));
  const std::optional<std::string> vision_file = args.optional("vision");
  VisionConfig vision =
      load_vision_config(vision_file ? std::filesystem::path(*vision_file)
                                     : default_vision_config_path(data_paths().config));
  if (const auto needle = args.optional("needle")) vision.needle = load_needle_file(*needle);
  const long long max_frames = args.integer("max-frames", 0, 0, 100000000);
  const std::vector<double> rate =
      args.has("frame-rate") ? args.numbers("frame-rate", 1) : std::vector<double>{25.0};
  if (!(rate[0] > 0.0 && rate[0] <= 1000.0)) {
    throw usage_error("--frame-rate must be in (0, 1000] Hz");
  }
  std::unique_ptr<StereoSource> source =
      from_recording
          ? open_recording(*args.optional("mcap"), rig.image_size())
          : open_source(args.required("left"), args.required("right"), rate[0], rig.image_size());
  std::ofstream out;
  if (const auto file = args.optional("out")) {
    out.open(*file);
    if (!out) throw CliError("io", "cannot write " + *file, 1);
  }

  // One core, as the real-time pipeline's tracking and estimation threads run it.
  cv::setNumThreads(0);
  Perception perception(rig, vision);
  std::vector<double> latency_s;
  nlohmann::json results = nlohmann::json::array();
  int frames = 0, tracked = 0, partial = 0, lost = 0, refused = 0, source_errors = 0;
  double perception_s = 0.0;
  const auto wall_start = std::chrono::steady_clock::now();
  while (!source->exhausted() && (max_frames == 0 || frames < max_frames)) {
    Result<StereoFrame> next = source->next(Timestamp{0});
    if (!next) {
      if (source->exhausted()) break;
      ++source_errors;
      std::cerr << "needlepick track: " << next.status().message() << "\n";
      continue;
    }
    StereoFrame frame = std::move(next).value();
    // The recording's own clock: the tracker's motion models see the camera's frame times,
    // however fast the files are read.
    frame.capture_stamp = frame.left_source_stamp;
    const std::int64_t index = frame.left_index;
    ++frames;
    const auto t0 = std::chrono::steady_clock::now();
    Result<PerceptionOutput> p = perception.step(frame, frame.capture_stamp);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    perception_s += dt;
    latency_s.push_back(dt);
    nlohmann::json r = {{"index", index}};
    if (!p) {
      // Refused by the frame check (a frozen camera, eyes out of sync): nothing seen.
      ++refused;
      ++lost;
      r["state"] = "lost";
      r["refused"] = p.status().message();
      r["markers_E"] = {nullptr, nullptr, nullptr};
      r["center_E"] = r["normal_E"] = r["X_EN"] = nullptr;
    } else {
      const NeedleEstimate& n = p->needle;
      const bool has_pose = n.state != NeedleTrackState::kLost;
      r["state"] = std::string(needle_track_state_name(n.state));
      (n.state == NeedleTrackState::kTracked ? tracked : has_pose ? partial : lost) += 1;
      nlohmann::json markers = nlohmann::json::array();
      for (const Marker3d& m : p->markers_E) {
        markers.push_back(m.valid ? vec(m.p_E) : nlohmann::json(nullptr));
      }
      r["markers_E"] = markers;
      r["center_E"] = has_pose ? vec(n.X_EN.translation()) : nlohmann::json(nullptr);
      r["normal_E"] = has_pose ? vec(n.X_EN.linear().col(2)) : nlohmann::json(nullptr);
      r["X_EN"] = has_pose ? pose_rows(n.X_EN) : nlohmann::json(nullptr);
    }
    if (out.is_open()) out << r.dump() << "\n";
    results.push_back(std::move(r));
  }
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  if (out.is_open() && !out.flush())
    throw CliError("io", "cannot write " + *args.optional("out"), 1);
  if (frames == 0) throw CliError("camera", "no stereo pair could be read", 1);
  nlohmann::json summary = {
      {"frames", frames},
      {"tracked", tracked},
      {"partial", partial},
      {"lost", lost},
      {"refused", refused},
      {"source_errors", source_errors},
      {"pairs_per_s", perception_s > 0.0 ? frames / perception_s : 0.0},
      {"latency_ms",
       {{"median", percentile(latency_s, 0.5) * 1e3}, {"p95", percentile(latency_s, 0.95) * 1e3}}},
      {"wall_s", wall_s},
      {"image_size_px", {rig.image_size().width, rig.image_size().height}},
      {"results", std::move(results)}};
  if (const auto* recording = dynamic_cast<const McapStereoSource*>(source.get())) {
    const StereoSourceStats& st = recording->stats();
    summary["recording"] = {{"file", *args.optional("mcap")},
                            {"indexed", recording->indexed()},
                            {"truncation", recording->truncation()},
                            {"left_images", recording->left_images()},
                            {"right_images", recording->right_images()},
                            {"pairs", st.pairs_delivered},
                            {"unpaired", st.unpaired},
                            {"out_of_sync", st.out_of_sync},
                            {"bad_frames", st.bad_frames}};
  }
  return summary;
}

}  // namespace

std::vector<Subcommand> track_commands() {
  return {
      {"track",
       "needlepick track (--left GLOB|VIDEO --right GLOB|VIDEO | --mcap FILE.mcap) --stereo "
       "stereo.yaml [--needle needle.json] [--vision vision.json] [--out results.jsonl] "
       "[--max-frames N] [--frame-rate HZ]",
       "Runs perception alone (frame check, marker tracking, triangulation, needle pose) on "
       "recorded stereo images: two globs (each eye's files sorted by name, paired by "
       "position), two video files, or (--mcap) the /camera/left/image and /camera/right/image "
       "channels of an MCAP recording such as `run --record` writes (eyes paired by log time, "
       "the tracker clocked by the recording's stamps; \"recording\" in the output counts its "
       "images and refused pairs), of the size the stereo calibration (calibrate stereo) was "
       "made for. Prints the counts of tracked, partial and lost pairs, the throughput of "
       "perception on one core (pairs_per_s), its latency per pair, and per pair the markers "
       "(tip, middle, tail), the needle centre, normal and pose X_EN in the left camera frame "
       "E, in metres. --needle: the needle fields of vision.json in a file of their own; "
       "--out: the same results as JSON lines; --frame-rate: the rate of --left/--right images "
       "(default 25).",
       track},
  };
}

}  // namespace needlepick::app
