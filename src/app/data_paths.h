// Where the shipped data of this installation lives (config/ and web/), found at run time so
// that an installed prefix works wherever it is copied: $NEEDLEPICK_DATA_DIR when set, else
// ../share/needlepick beside the running executable (<prefix>/bin/needlepick reads
// <prefix>/share/needlepick). The build tree has the same layout (build/bin, build/share/needlepick
// linking to the checkout's config/ and web/), so a built binary finds its data the same way.
// Only the executables resolve this; the libraries take the directories as arguments.
#pragma once

#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>

namespace needlepick::app {

/// The environment variable that names the data directory (the one holding config/ and web/).
inline constexpr const char* kDataDirVariable = "NEEDLEPICK_DATA_DIR";

/// The data directory and its parts; absolute paths.
struct DataPaths {
  /// Holds config/ and web/. Default <prefix>/share/needlepick.
  std::filesystem::path root;
  /// root/config: the shipped configuration, its schemas and the calibration files.
  std::filesystem::path config;
  /// root/web: the status page and the vendored libraries the server serves.
  std::filesystem::path web;
  /// How root was found, for messages: "NEEDLEPICK_DATA_DIR" or "the executable <path>".
  std::string found_from;
};

/// The data directory cannot be found: the message names every place looked at and how to set
/// NEEDLEPICK_DATA_DIR.
class DataDirError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Resolves the data directory from `override_dir` (NEEDLEPICK_DATA_DIR's value; nullopt or
/// empty when unset), else from `executable` (its ../share/needlepick). A relative override is
/// taken relative to the current directory. Throws DataDirError when the directory or its
/// config/ is missing; web/ is checked by the command that serves it.
DataPaths resolve_data_paths(const std::optional<std::string>& override_dir,
                             const std::filesystem::path& executable);

/// This process's data directory: resolve_data_paths($NEEDLEPICK_DATA_DIR, /proc/self/exe),
/// resolved on first use. Throws DataDirError (again on every call) when it cannot be found.
const DataPaths& data_paths();

}  // namespace needlepick::app
