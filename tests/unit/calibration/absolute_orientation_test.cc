#include "calibration/absolute_orientation.h"

#include <Eigen/Geometry>
#include <catch2/catch.hpp>
#include <random>

using namespace needlepick;

namespace {

Pose random_pose(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Pose X = Pose::Identity();
  X.rotate(Eigen::AngleAxisd(3.0 * u(rng), Vector3(u(rng), u(rng), u(rng)).normalized()));
  X.translation() = Vector3(0.1 * u(rng), 0.1 * u(rng), -0.15 + 0.05 * u(rng));
  return X;
}

// Board-like points: a 5x2 grid of 10 mm squares (coplanar, as the paper's corner touches).
std::vector<Vector3> board_points() {
  std::vector<Vector3> p;
  for (int i = 0; i < 5; ++i) {
    for (int j = 0; j < 2; ++j) p.emplace_back(0.01 * i, 0.01 * j, 0.0);
  }
  return p;
}

std::vector<PointPair> make_pairs(const Pose& X_AB, const std::vector<Vector3>& p_B,
                                  std::mt19937_64& rng, double noise_m) {
  std::normal_distribution<double> n(0.0, noise_m);
  std::vector<PointPair> pairs;
  for (const Vector3& b : p_B) {
    pairs.push_back({X_AB * b + Vector3(n(rng), n(rng), n(rng)), b});
  }
  return pairs;
}

Pose umeyama_of(const std::vector<PointPair>& pairs) {
  Eigen::Matrix3Xd src(3, static_cast<long>(pairs.size()));
  Eigen::Matrix3Xd dst(3, static_cast<long>(pairs.size()));
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    src.col(static_cast<long>(i)) = pairs[i].p_B;
    dst.col(static_cast<long>(i)) = pairs[i].p_A;
  }
  Pose X;
  X.matrix() = Eigen::umeyama(src, dst, false);
  return X;
}

}  // namespace

TEST_CASE("Horn recovers exact transforms", "[calibration][property]") {
  std::mt19937_64 rng(GENERATE(range(1, 51)));
  const Pose X_AB = random_pose(rng);
  const auto pairs = make_pairs(X_AB, board_points(), rng, 0.0);
  const Result<Pose> X = horn_absolute_orientation(pairs);
  REQUIRE(X.is_ok());
  CHECK((X->translation() - X_AB.translation()).norm() < 1e-12);
  CHECK(rotation_angle_between(X->linear(), X_AB.linear()) < 1e-9);
  CHECK(is_rotation(X->linear(), 1e-12));
}

TEST_CASE("Horn agrees with Eigen::umeyama and ground truth under noise",
          "[calibration][property]") {
  std::mt19937_64 rng(GENERATE(range(100, 150)));
  const Pose X_AB = random_pose(rng);
  std::vector<Vector3> p_B;
  std::uniform_real_distribution<double> u(-0.03, 0.03);
  for (int i = 0; i < 20; ++i) p_B.emplace_back(u(rng), u(rng), u(rng));
  const auto pairs = make_pairs(X_AB, p_B, rng, 0.0005);
  const Result<Pose> horn = horn_absolute_orientation(pairs);
  REQUIRE(horn.is_ok());
  const Pose ume = umeyama_of(pairs);
  // Both are the same least-squares optimum.
  CHECK((horn->translation() - ume.translation()).norm() < 1e-9);
  CHECK(rotation_angle_between(horn->linear(), ume.linear()) < 1e-9);
  // And close to the truth for 0.5 mm noise over a 6 cm cloud.
  CHECK((horn->translation() - X_AB.translation()).norm() < 0.002);
  CHECK(rotation_angle_between(horn->linear(), X_AB.linear()) < 0.05);
}

TEST_CASE("Robust registration rejects gross outliers", "[calibration]") {
  std::mt19937_64 rng(GENERATE(7, 8, 9));
  const Pose X_AB = random_pose(rng);
  auto pairs = make_pairs(X_AB, board_points(), rng, 0.0003);
  // Two touches that slipped by 2 cm and 8 mm.
  pairs[3].p_A += Vector3(0.02, 0.0, 0.0);
  pairs[7].p_A += Vector3(0.0, -0.006, 0.005);
  const Result<RegistrationResult> r = register_points(pairs);
  REQUIRE(r.is_ok());
  CHECK(r->outliers == std::vector<int>{3, 7});
  CHECK(r->inliers.size() == 8);
  CHECK(r->rms_m < 0.001);
  CHECK(r->max_m < 0.0015);
  CHECK((r->X_AB.translation() - X_AB.translation()).norm() < 0.002);
  CHECK(r->residuals_m[3] > 0.015);
  // Without the robust step the outliers drag the plain fit off by millimetres.
  const Result<Pose> plain = horn_absolute_orientation(pairs);
  REQUIRE(plain.is_ok());
  CHECK((plain->translation() - X_AB.translation()).norm() >
        (r->X_AB.translation() - X_AB.translation()).norm());
}

TEST_CASE("Registration refuses degenerate input", "[calibration]") {
  SECTION("fewer than three pairs") {
    const std::vector<PointPair> pairs{{Vector3(0, 0, 0), Vector3(0, 0, 0)},
                                       {Vector3(1, 0, 0), Vector3(1, 0, 0)}};
    const auto r = horn_absolute_orientation(pairs);
    REQUIRE_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Catch::Contains("at least 3"));
  }
  SECTION("collinear points") {
    std::vector<PointPair> pairs;
    for (int i = 0; i < 6; ++i) pairs.push_back({Vector3(0.01 * i, 0, 0), Vector3(0, 0.01 * i, 0)});
    const auto r = register_points(pairs);
    REQUIRE_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Catch::Contains("collinear"));
  }
  SECTION("non-finite") {
    std::vector<PointPair> pairs{{Vector3(0, 0, 0), Vector3(0, 0, 0)},
                                 {Vector3(1, 0, 0), Vector3(1, 0, 0)},
                                 {Vector3(0, std::nan(""), 0), Vector3(0, 1, 0)}};
    CHECK_FALSE(horn_absolute_orientation(pairs).is_ok());
  }
  SECTION("no consensus") {
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(-0.05, 0.05);
    std::vector<PointPair> pairs;
    for (int i = 0; i < 8; ++i) {
      pairs.push_back({Vector3(u(rng), u(rng), u(rng)), Vector3(u(rng), u(rng), u(rng))});
    }
    const auto r = register_points(pairs);
    REQUIRE_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Catch::Contains("agree"));
  }
}
