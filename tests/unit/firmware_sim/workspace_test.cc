#include "firmware_sim/world/workspace.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <random>
#include <stdexcept>

#include "scene_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_world;

TEST_CASE("Default workspace: floor and two walls meeting at W's origin",
          "[firmware_sim][workspace]") {
  const Workspace ws;
  const auto& planes = ws.planes_W();
  REQUIRE(planes.size() == 3);
  CHECK(planes[0].name == "floor");
  CHECK(planes[0].normal().isApprox(Vector3::UnitZ()));
  CHECK(planes[1].name == "wall_x");
  CHECK(planes[1].normal().isApprox(Vector3::UnitX()));
  CHECK(planes[2].name == "wall_y");
  CHECK(planes[2].normal().isApprox(Vector3::UnitY()));
  for (const WorkspacePlane& p : planes) {
    CHECK(is_rotation(p.X_AB.linear(), 1e-12));
    CHECK(p.point().norm() == 0.0);
    // The far inner corner lies on the plane and inside the board.
    const Vector3 c = p.inner_corner(p.squares_x() - 1, p.squares_y() - 1);
    CHECK(std::abs(p.signed_distance(c)) < 1e-15);
    CHECK(p.within_extent(c));
  }
  CHECK(planes[0].squares_x() == 12);
  CHECK(planes[0].squares_y() == 12);
  CHECK(planes[1].squares_y() == 10);
  // Free space is the positive octant.
  const Vector3 inside(0.05, 0.04, 0.03);
  CHECK(ws.clearance(inside) == Approx(0.03));
  CHECK(ws.clearance(Vector3(0.05, 0.04, -0.002)) == Approx(-0.002));
  CHECK(std::isinf(ws.clearance(Vector3(0.5, 0.5, 0.5))));
  CHECK(WorkspacePlane::is_dark(0, 0));
  CHECK_FALSE(WorkspacePlane::is_dark(0, 1));
}

TEST_CASE("Workspace planes in another frame keep distances", "[firmware_sim][workspace]") {
  const Workspace ws;
  std::mt19937_64 rng(GENERATE(range(1, 11)));
  const Pose X_RW = testing::random_pose(rng, 0.3);
  const auto planes_R = ws.planes_in(X_RW);
  std::uniform_real_distribution<double> u(-0.05, 0.15);
  const Vector3 p_W(u(rng), u(rng), u(rng));
  for (std::size_t i = 0; i < planes_R.size(); ++i) {
    CHECK(planes_R[i].signed_distance(X_RW * p_W) ==
          Approx(ws.planes_W()[i].signed_distance(p_W)).margin(1e-12));
    CHECK(planes_R[i].within_extent(X_RW * p_W) == ws.planes_W()[i].within_extent(p_W));
    CHECK(planes_R[i].normal().norm() == Approx(1.0));
  }
}

TEST_CASE("Workspace validation", "[firmware_sim][workspace]") {
  WorkspaceConfig c;
  c.extent_x_m = 0.125;  // 12.5 squares
  CHECK_THROWS_AS(Workspace(c), std::invalid_argument);
  c = {};
  c.floor = c.wall_x = c.wall_y = false;
  CHECK_THROWS_AS(Workspace(c), std::invalid_argument);
  c = {};
  c.wall_y = false;
  CHECK(Workspace(c).planes_W().size() == 2);
}
