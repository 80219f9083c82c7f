// Reading and writing calibrated rigid transforms (X_RW, X_EW, …) as OpenCV FileStorage YAML,
// the format of every needlepick calibration file.
#pragma once

#include <filesystem>
#include <map>
#include <string>

#include "core/frames.h"

namespace needlepick {

/// Writes `X` as a 4x4 matrix node `name` plus scalar metadata (e.g. rms_m) to a YAML file.
/// Throws std::runtime_error when the file cannot be written.
void save_transform(const std::filesystem::path& path, const std::string& name, const Pose& X,
                    const std::map<std::string, double>& metadata = {});

/// Reads the 4x4 node `name`. Throws ConfigError naming the file and field when the file is
/// missing or corrupt, the node is absent or not 4x4, or the matrix is not a finite rigid
/// transform.
Pose load_transform(const std::filesystem::path& path, const std::string& name);

}  // namespace needlepick
