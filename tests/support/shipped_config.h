// The shipped configuration the tests read, found as the executables find theirs
// (app/data_paths.h): the test executables live in build/tests, so this is
// build/share/needlepick/config, a link to the checkout's config/.
#pragma once

#include <filesystem>

#include "app/data_paths.h"

namespace needlepick {

inline const std::filesystem::path& shipped_config_dir() { return app::data_paths().config; }

}  // namespace needlepick
