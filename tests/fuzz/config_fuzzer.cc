// Fuzz target: the JSON config loaders — parse_json_text (core/config.h) and, on what parses, the
// typed loaders of the task (control/task_config.h), the perception settings
// (vision/vision_config.h, with their to_json round trip), a stereo source section and the
// system file (app/system_config.h, as if it sat in config/, so that its relative file names
// resolve). A loader may refuse a document only with a ConfigError; any other exception escaping
// is a finding (it would surface as a crash or an unhelpful message at start-up).
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <string>
#include <string_view>
#include <typeinfo>

#include "app/system_config.h"
#include "control/task_config.h"
#include "core/config.h"
#include "fuzz_check.h"
#include "vision/vision_config.h"

#ifndef NEEDLEPICK_CONFIG_DIR
#error "NEEDLEPICK_CONFIG_DIR must be defined by the build"
#endif

namespace {

using namespace needlepick;

// Runs one loader; returns whether it accepted the document.
template <typename Load>
bool only_config_errors(const char* loader, Load load) {
  try {
    load();
    return true;
  } catch (const ConfigError& e) {
    NEEDLEPICK_FUZZ_CHECK(!e.file().empty());
    return false;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s let a %s escape: %s\n", loader, typeid(e).name(), e.what());
    std::abort();
  } catch (...) {
    std::fprintf(stderr, "%s let a non-std exception escape\n", loader);
    std::abort();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  nlohmann::json doc;
  if (!only_config_errors("parse_json_text", [&] { doc = parse_json_text(text, "fuzz.json"); })) {
    return 0;
  }

  only_config_errors("parse_task_config", [&] {
    const control::TaskConfig c = control::parse_task_config(doc, "task.json");
    control::validate(c);  // what the loader accepts is valid
  });

  only_config_errors("parse_vision_config", [&] {
    const VisionConfig c = parse_vision_config(doc, "vision.json");
    // to_json writes what parse reads back to the same settings.
    const nlohmann::json written = to_json(c);
    NEEDLEPICK_FUZZ_CHECK(to_json(parse_vision_config(written, "written.json")) == written);
  });

  only_config_errors("parse_stereo_source_config", [&] {
    if (!doc.is_object()) return;
    ConfigReader root(doc, "source.json");
    (void)parse_stereo_source_config(root, "/nonexistent");
  });

  only_config_errors("parse_system_config", [&] {
    (void)app::parse_system_config(
        doc, std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "system.fuzz.json");
  });
  return 0;
}
