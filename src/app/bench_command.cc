#include "app/bench_command.h"

#include <iostream>
#include <limits>
#include <stdexcept>
#include <string>

#include "bench/tracking_bench.h"

namespace needlepick::app {
namespace {

std::vector<std::string> parse_peers(const std::string& text) {
  // "none" runs ours alone (an empty value would be easy to pass by accident).
  if (text == "none") return {};
  std::vector<std::string> peers;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = text.find(',', start);
    peers.push_back(
        text.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return peers;
}

nlohmann::json tracking_command(const std::vector<std::string>& raw) {
  const Arguments args(raw,
                       {"frames", "seed", "resolution", "peers", "peer-box-px", "threads", "scene",
                        "camera", "vision", "frames-out"},
                       {"no-occlusion"});
  bench::BenchTrackingOptions options;
  options.frames = static_cast<int>(args.integer("frames", options.frames, 2, 100000));
  options.seed =
      static_cast<std::uint64_t>(args.integer("seed", 1, 0, std::numeric_limits<long long>::max()));
  if (const auto r = args.optional("resolution"))
    options.resolution = parse_resolution(*r, "--resolution");
  if (const auto p = args.optional("peers")) options.peers = parse_peers(*p);
  options.occlusion = !args.has("no-occlusion");
  options.threads = static_cast<int>(args.integer("threads", options.threads, 1, 64));
  if (const auto b = args.optional("peer-box-px")) {
    const std::vector<double> v = parse_number_list(*b, "--peer-box-px");
    if (v.size() != 1) throw usage_error("--peer-box-px takes one number of pixels");
    options.peer_box_px = v[0];
  }
  if (const auto s = args.optional("scene")) options.scene_config = *s;
  if (const auto c = args.optional("camera")) options.camera_calibration = *c;
  if (const auto v = args.optional("vision")) options.vision_config = *v;
  if (const auto f = args.optional("frames-out")) options.frames_out = *f;
  options.progress = &std::cerr;
  try {
    bench::validate(options);
  } catch (const std::invalid_argument& e) {
    // validate() names the field; say which argument it came from.
    throw usage_error(std::string("--") + e.what());
  }
  std::cerr << "bench tracking: " << options.frames << " frames at " << options.resolution.width
            << "x" << options.resolution.height << ", seed " << options.seed
            << (options.occlusion ? ", with" : ", without") << " occlusion episodes\n";
  return bench::run_tracking_benchmark(options);
}

}  // namespace

std::vector<Subcommand> bench_commands() {
  return {
      {"bench tracking",
       "needlepick bench tracking [--frames N] [--seed S] [--resolution WxH] "
       "[--peers csrt,kcf|none] [--no-occlusion] [--peer-box-px PX] [--threads N] "
       "[--scene FILE] [--camera FILE] [--vision FILE] [--frames-out FILE]",
       "Renders a seeded synthetic sequence of the assistant moving the needle with episodes of "
       "tool occlusion and runs our marker tracker and OpenCV's CSRT and KCF (one per marker per "
       "eye, initialised from ground truth) on the same frames; reports throughput, detection, "
       "3D marker and needle pose errors against ground truth, latency and recovery after "
       "occlusion. Defaults: 300 frames, seed 1, 640x480, peers csrt,kcf, one OpenCV thread.",
       tracking_command},
  };
}

}  // namespace needlepick::app
