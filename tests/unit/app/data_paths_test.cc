#include "app/data_paths.h"

#include <unistd.h>

#include <catch2/catch.hpp>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "support/shipped_config.h"
#include "support/temp_dir.h"

using needlepick::app::DataDirError;
using needlepick::app::DataPaths;
using needlepick::app::resolve_data_paths;

using needlepick::testing::TempDir;

namespace {

/// A fresh directory under the system's temporary directory, removed at the end of the test.
/// The message of the DataDirError `resolve` throws ("" when it throws none).
template <typename F>
std::string data_dir_error(F resolve) {
  try {
    resolve();
  } catch (const DataDirError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("The data directory is share/needlepick beside the executable's directory",
          "[app][data_paths]") {
  TempDir prefix("data_paths_test");
  std::filesystem::create_directories(prefix.path() / "share/needlepick/config");
  const DataPaths paths = resolve_data_paths(std::nullopt, prefix.path() / "bin" / "needlepick");
  CHECK(paths.root == prefix.path() / "share/needlepick");
  CHECK(paths.config == prefix.path() / "share/needlepick/config");
  CHECK(paths.web == prefix.path() / "share/needlepick/web");
  CHECK(paths.found_from == "the executable " + (prefix.path() / "bin/needlepick").string());
  // An empty variable counts as unset.
  CHECK(resolve_data_paths(std::string(), prefix.path() / "bin/needlepick").root == paths.root);
}

TEST_CASE("NEEDLEPICK_DATA_DIR overrides the executable's location", "[app][data_paths]") {
  TempDir data("data_paths_test");
  std::filesystem::create_directories(data.path() / "config");
  const DataPaths paths = resolve_data_paths(data.path().string(), "/nonexistent/bin/needlepick");
  CHECK(paths.root == data.path());
  CHECK(paths.config == data.path() / "config");
  CHECK(paths.found_from == "NEEDLEPICK_DATA_DIR");
}

TEST_CASE("A missing data directory or config/ is refused naming where it looked",
          "[app][data_paths]") {
  TempDir prefix("data_paths_test");
  SECTION("no share/needlepick beside the executable") {
    const std::string message = data_dir_error(
        [&] { (void)resolve_data_paths(std::nullopt, prefix.path() / "bin/needlepick"); });
    CHECK_THAT(message, Catch::Contains((prefix.path() / "share/needlepick").string()));
    CHECK_THAT(message, Catch::Contains((prefix.path() / "bin/needlepick").string()));
    CHECK_THAT(message, Catch::Contains("NEEDLEPICK_DATA_DIR"));
  }
  SECTION("NEEDLEPICK_DATA_DIR names no directory") {
    const std::filesystem::path missing = prefix.path() / "missing";
    const std::string message =
        data_dir_error([&] { (void)resolve_data_paths(missing.string(), "/usr/bin/needlepick"); });
    CHECK_THAT(message, Catch::Contains(missing.string()));
    CHECK_THAT(message, Catch::Contains("from NEEDLEPICK_DATA_DIR"));
  }
  SECTION("a data directory without config/") {
    std::filesystem::create_directories(prefix.path() / "share/needlepick/web");
    const std::string message = data_dir_error(
        [&] { (void)resolve_data_paths(std::nullopt, prefix.path() / "bin/needlepick"); });
    CHECK_THAT(message, Catch::Contains("has no config/"));
    CHECK_THAT(message, Catch::Contains((prefix.path() / "share/needlepick").string()));
  }
  SECTION("a file where the directory should be") {
    std::filesystem::create_directories(prefix.path() / "share");
    std::ofstream(prefix.path() / "share/needlepick") << "not a directory\n";
    CHECK_THAT(data_dir_error([&] {
                 (void)resolve_data_paths(std::nullopt, prefix.path() / "bin/needlepick");
               }),
               Catch::Contains("is not a directory"));
  }
  SECTION("no executable path and no variable") {
    CHECK_THAT(data_dir_error([&] { (void)resolve_data_paths(std::nullopt, {}); }),
               Catch::Contains("NEEDLEPICK_DATA_DIR is not set"));
  }
}

TEST_CASE("The build tree's executables find the checkout's configuration", "[app][data_paths]") {
  // build/tests/app_data_paths_test -> build/share/needlepick, which links to the checkout.
  CHECK(std::filesystem::is_regular_file(needlepick::shipped_config_dir() / "system.sim.json"));
  CHECK(std::filesystem::equivalent(needlepick::shipped_config_dir(), NEEDLEPICK_CONFIG_DIR));
}
