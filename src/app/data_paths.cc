#include "app/data_paths.h"

#include <cstdlib>
#include <system_error>

namespace needlepick::app {
namespace {

bool directory_exists(const std::filesystem::path& p) {
  std::error_code ec;  // a path the file system refuses counts as missing
  return std::filesystem::is_directory(p, ec);
}

DataPaths checked(std::filesystem::path root, std::string found_from) {
  std::error_code ec;
  const std::filesystem::path absolute = std::filesystem::absolute(root, ec);
  if (!ec) root = absolute.lexically_normal();
  const std::string hint = std::string(" (set ") + kDataDirVariable +
                           " to the directory holding config/ and web/, e.g. "
                           "<prefix>/share/needlepick)";
  if (!directory_exists(root)) {
    throw DataDirError("no data directory: " + root.string() + ", from " + found_from +
                       ", is not a directory" + hint);
  }
  DataPaths paths;
  paths.root = root;
  paths.config = root / "config";
  paths.web = root / "web";
  paths.found_from = std::move(found_from);
  if (!directory_exists(paths.config)) {
    throw DataDirError("data directory " + root.string() + " (from " + paths.found_from +
                       ") has no config/ directory" + hint);
  }
  return paths;
}

}  // namespace

DataPaths resolve_data_paths(const std::optional<std::string>& override_dir,
                             const std::filesystem::path& executable) {
  if (override_dir && !override_dir->empty()) {
    return checked(*override_dir, kDataDirVariable);
  }
  if (executable.empty()) {
    throw DataDirError(std::string("no data directory: the running executable's path is unknown "
                                   "and ") +
                       kDataDirVariable + " is not set");
  }
  return checked(executable.parent_path().parent_path() / "share" / "needlepick",
                 "the executable " + executable.string());
}

const DataPaths& data_paths() {
  // A static initialised by a throwing call is retried on the next call, so every caller of a
  // broken installation gets the error.
  static const DataPaths paths = [] {
    const char* env = std::getenv(kDataDirVariable);
    std::error_code ec;
    const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
    return resolve_data_paths(env != nullptr ? std::optional<std::string>(env) : std::nullopt,
                              ec ? std::filesystem::path() : exe);
  }();
  return paths;
}

}  // namespace needlepick::app
