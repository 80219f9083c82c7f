#include <catch2/catch.hpp>

#include "synthetic_scene.h"
#include "vision/marker_identifier.h"

namespace needlepick {
namespace {

const Timestamp kIdentifierT0 = from_seconds(10.0);

/// One candidate per marker position, in the order `order` (indices into the markers), with
/// blob indices equal to the candidate index in each eye.
std::vector<PairCandidate> identifier_candidates(const std::array<Vector3, kMarkerCount>& markers_E,
                                                 const std::vector<std::size_t>& order) {
  std::vector<PairCandidate> pairs;
  for (std::size_t k = 0; k < order.size(); ++k) {
    pairs.push_back({static_cast<int>(k), static_cast<int>(k), 0.1, markers_E[order[k]]});
  }
  return pairs;
}

struct IdentifierFixture {
  NeedleModel model;
  MarkerTrackerConfig config;
  MarkerIdentifier identifier{model, config};
  Pose X_EN = test::needle_pose(Vector3(0.002, -0.001, 0.08), 0.2, -0.1, 0.7);
  std::array<Vector3, kMarkerCount> markers_E{};

  IdentifierFixture() {
    for (MarkerId id : kAllMarkers) markers_E[index_of(id)] = X_EN * model.marker_N(id);
  }
};

}  // namespace

TEST_CASE("three identifier_candidates are named by the needle's unequal marker gaps in any order",
          "[vision][marker_identifier]") {
  IdentifierFixture f;
  const std::vector<std::size_t> order =
      GENERATE(std::vector<std::size_t>{0, 1, 2}, std::vector<std::size_t>{2, 0, 1},
               std::vector<std::size_t>{1, 2, 0});
  std::vector<PairCandidate> pairs = identifier_candidates(f.markers_E, order);
  // A stray candidate 2 cm away changes nothing.
  pairs.push_back({3, 3, 0.2, f.markers_E[0] + Vector3(0.02, 0.0, 0.0)});
  const MarkerAssignment a = f.identifier.identify(pairs, kIdentifierT0);
  REQUIRE(a.paired_count() == 3);
  for (std::size_t k = 0; k < order.size(); ++k) {
    INFO("candidate " << k);
    CHECK(a.left[order[k]] == static_cast<int>(k));
    CHECK(a.right[order[k]] == static_cast<int>(k));
  }
}

TEST_CASE("two identifier_candidates are named only with a recent memory of where they were",
          "[vision][marker_identifier]") {
  IdentifierFixture f;
  const std::vector<PairCandidate> pairs =
      identifier_candidates(f.markers_E, {2, 1});  // tail, middle
  // No memory: no guess.
  CHECK(f.identifier.identify(pairs, kIdentifierT0).paired_count() == 0);
  for (std::size_t m = 0; m < kMarkerCount; ++m)
    f.identifier.remember(m, f.markers_E[m], kIdentifierT0);
  CHECK(f.identifier.recent(0, kIdentifierT0 + from_seconds(1.0)));
  const MarkerAssignment a = f.identifier.identify(pairs, kIdentifierT0 + from_seconds(1.0));
  CHECK(a.paired_count() == 2);
  CHECK(a.left[2] == 0);
  CHECK(a.left[1] == 1);
  CHECK(a.left[0] == -1);
  // The memory expires after identity_memory_s (3 s).
  CHECK_FALSE(f.identifier.any_recent(kIdentifierT0 + from_seconds(3.5)));
  CHECK(f.identifier.identify(pairs, kIdentifierT0 + from_seconds(3.5)).paired_count() == 0);
}

TEST_CASE("a lone candidate is named only when clearly nearest one remembered marker",
          "[vision][marker_identifier]") {
  IdentifierFixture f;
  for (std::size_t m = 0; m < kMarkerCount; ++m)
    f.identifier.remember(m, f.markers_E[m], kIdentifierT0);
  const Timestamp t = kIdentifierT0 + from_seconds(0.5);
  const MarkerAssignment a =
      f.identifier.identify(identifier_candidates(f.markers_E, {1}), t);  // the middle marker
  CHECK(a.paired_count() == 1);
  CHECK(a.left[1] == 0);
  // Half-way between two remembered markers: no name.
  const Vector3 between = 0.5 * (f.markers_E[0] + f.markers_E[1]);
  CHECK(f.identifier.identify({{0, 0, 0.1, between}}, t).paired_count() == 0);
  // Beyond half the memory gate (5 mm) from every memory: no name.
  const Vector3 away = f.markers_E[1] + Vector3(0.0, 0.0, 0.006);
  CHECK(f.identifier.identify({{0, 0, 0.1, away}}, t).paired_count() == 0);
}

TEST_CASE("the identifier remembers the last triple until reset", "[vision][marker_identifier]") {
  IdentifierFixture f;
  CHECK_FALSE(f.identifier.has_triple());
  f.identifier.remember_triple(f.markers_E);
  REQUIRE(f.identifier.has_triple());
  CHECK((f.identifier.triple_E()[2] - f.markers_E[2]).norm() == 0.0);
  CHECK(f.identifier.model_distance_m(0, 2) ==
        Approx((f.markers_E[0] - f.markers_E[2]).norm()).epsilon(1e-9));
  f.identifier.remember(0, f.markers_E[0], kIdentifierT0);
  f.identifier.reset();
  CHECK_FALSE(f.identifier.has_triple());
  CHECK_FALSE(f.identifier.any_recent(kIdentifierT0));
}

}  // namespace needlepick
