// `calibrate simulate` through its function, with few views and scan points to stay fast: the
// recovered calibration must be near the simulator's truth and the files must load back.
#include "bench/simulated_calibration.h"

#include <catch2/catch.hpp>
#include <filesystem>

#include "calibration/transform_file.h"
#include "vision/stereo_rig.h"

using namespace needlepick;
using needlepick::bench::mean_distance_to_fitted_plane;
using needlepick::bench::run_simulated_calibration;
using needlepick::bench::SimulatedCalibrationOptions;

TEST_CASE("mean_distance_to_fitted_plane is the paper's D_mean", "[bench][calibrate]") {
  // Points alternately 1 mm above and below a tilted plane: the fit is the plane, D_mean 1 mm.
  const Vector3 n = Vector3(0.2, -0.3, 1.0).normalized();
  const Vector3 u = n.unitOrthogonal();
  const Vector3 v = n.cross(u);
  std::vector<Vector3> points;
  for (int i = 0; i < 10; ++i) {
    for (int j = 0; j < 10; ++j) {
      const double side = (i + j) % 2 == 0 ? 1.0 : -1.0;
      points.push_back(Vector3(0.1, 0.2, 0.3) + 0.01 * i * u + 0.01 * j * v + side * 1e-3 * n);
    }
  }
  CHECK(mean_distance_to_fitted_plane(points) == Approx(1e-3).margin(1e-9));
  CHECK_THROWS_AS(mean_distance_to_fitted_plane({Vector3::Zero(), Vector3::UnitX()}),
                  std::invalid_argument);
}

TEST_CASE("calibrate simulate recovers the simulator's calibration", "[bench][calibrate]") {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / "needlepick_calibrate_simulate_test";
  std::filesystem::remove_all(dir);
  SimulatedCalibrationOptions options;
  options.seed = 3;
  options.out_dir = dir;
  options.stereo_views = 8;
  options.scan_points = 45;
  const nlohmann::json r = run_simulated_calibration(options);
  INFO(r.dump(2));

  CHECK(r["stereo"]["pairs_used"].get<int>() == 8);
  CHECK(r["stereo"]["rms_px"].get<double>() < 0.5);
  CHECK(r["stereo"]["baseline_error_mm"].get<double>() < 0.2);
  CHECK(r["stereo"]["focal_error_percent"]["left"].get<double>() < 2.0);
  CHECK(r["stereo"]["principal_point_error_px"]["left"].get<double>() < 5.0);

  CHECK(r["X_EW"]["position_error_mm"].get<double>() < 3.0);
  CHECK(r["X_EW"]["angle_error_deg"].get<double>() < 1.0);
  CHECK(r["X_EW"]["corner_error_mm"]["mean"].get<double>() < 2.0);
  CHECK(r["X_EW"]["paper_mm"].get<double>() == 0.88);

  CHECK(r["X_RW"]["corners"].get<int>() == 10);
  CHECK(r["X_RW"]["position_error_mm"].get<double>() < 3.0);
  CHECK(r["X_RW"]["angle_error_deg"].get<double>() < 1.5);
  CHECK(r["X_RW"]["residual_rms_mm"].get<double>() < 2.0);

  CHECK(r["plane_scan"]["points"].get<int>() >= 30);
  CHECK(r["plane_scan"]["mean_mm"].get<double>() < 2.0);
  CHECK(r["plane_scan"]["paper_mm"].get<double>() == 0.94);

  // The files the pipeline uses load back through the same validating readers.
  const StereoRig rig = StereoRig::load(dir / "stereo.yaml");
  CHECK(rig.image_size() == cv::Size(640, 480));
  CHECK_NOTHROW(load_transform(dir / "X_EW.yaml", "X_EW"));
  CHECK_NOTHROW(load_transform(dir / "X_RW.yaml", "X_RW"));
  CHECK(std::filesystem::exists(dir / "workspace" / "left.png"));
  CHECK(std::filesystem::exists(dir / "stereo" / "right_07.png"));
  std::filesystem::remove_all(dir);
}
