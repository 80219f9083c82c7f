#include "calibration/transform_file.h"

#include <catch2/catch.hpp>
#include <fstream>

#include "core/config.h"

using namespace needlepick;

namespace {
std::filesystem::path temp(const std::string& name) {
  return std::filesystem::temp_directory_path() / ("needlepick_tf_" + name);
}
std::string field_of(const std::filesystem::path& p) {
  try {
    load_transform(p, "X_RW");
  } catch (const ConfigError& e) {
    return e.field() + "|" + e.what();
  }
  return "no error";
}
}  // namespace

TEST_CASE("Transform files round trip and reject corrupt content", "[calibration]") {
  Pose X = Pose::Identity();
  X.rotate(Eigen::AngleAxisd(0.4, Vector3(0, 1, 1).normalized()));
  X.translation() = Vector3(0.01, 0.02, -0.15);
  const auto path = temp("ok.yaml");
  save_transform(path, "X_RW", X, {{"rms_m", 0.0009}});
  CHECK(load_transform(path, "X_RW").isApprox(X, 1e-15));

  SECTION("missing node") {
    CHECK_THAT(field_of(temp("nonexistent.yaml")), Catch::Contains("does not exist"));
  }
  SECTION("wrong node name") {
    save_transform(path, "X_EW", X);
    CHECK_THAT(field_of(path), Catch::StartsWith("X_RW|"));
  }
  SECTION("not a rotation") {
    Pose bad = X;
    bad.matrix()(0, 0) = 3.0;
    save_transform(path, "X_RW", bad);
    CHECK_THAT(field_of(path), Catch::Contains("rigid transform"));
  }
  SECTION("garbage file") {
    std::ofstream(path) << "%YAML:1.0\nX_RW: [1, 2\n";
    CHECK_THAT(field_of(path), Catch::Contains(path.string()));
  }
  std::filesystem::remove(path);
}
