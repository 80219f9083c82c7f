#include "vision/stereo_source.h"

#include <stdexcept>

#include "vision/image_sequence_stereo_source.h"
#include "vision/mcap_stereo_source.h"
#include "vision/video_stereo_source.h"

namespace needlepick {
namespace {

StereoSourceMakers& registered_kinds() {
  static StereoSourceMakers kinds;
  return kinds;
}

}  // namespace

void register_stereo_source_kind(const std::string& kind, StereoSourceMaker maker) {
  registered_kinds()[kind] = std::move(maker);
}

std::unique_ptr<StereoSource> make_stereo_source(const StereoSourceConfig& config,
                                                 const StereoSourceMakers& extra) {
  if (const auto it = extra.find(config.kind); it != extra.end()) return it->second(config);
  const StereoSourceMakers& registered = registered_kinds();
  if (const auto it = registered.find(config.kind); it != registered.end()) {
    return it->second(config);
  }
  if (config.kind == "video") return std::make_unique<VideoStereoSource>(config.video);
  if (config.kind == "image_sequence") {
    return std::make_unique<ImageSequenceStereoSource>(config.image_sequence);
  }
  if (config.kind == "mcap") return std::make_unique<McapStereoSource>(config.mcap);
  throw std::invalid_argument("unknown stereo source kind '" + config.kind +
                              "' (built in: video, image_sequence, mcap)");
}

}  // namespace needlepick
