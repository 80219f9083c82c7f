#include <catch2/catch.hpp>

#include "synthetic_scene.h"
#include "vision/stereo_matcher.h"

namespace needlepick {
namespace {

MarkerBlob matcher_blob_at(const cv::Point2d& p_px) {
  MarkerBlob b;
  b.centroid_px = p_px;
  b.length_px = 20.0;
  return b;
}

struct MatcherFixture {
  StereoRig rig = test::load_test_rig();
  Triangulator triangulator{rig};
  MarkerTrackerConfig config;
  StereoMatcher matcher{rig, triangulator, config};
};

}  // namespace

TEST_CASE("the stereo matcher pairs the projections of the same points and triangulates them",
          "[vision][stereo_matcher]") {
  MatcherFixture f;
  const std::array<Vector3, 3> points_E = {
      Vector3(0.004, -0.002, 0.08), Vector3(-0.003, 0.001, 0.085), Vector3(0.0, 0.006, 0.09)};
  // The right eye's blobs in another order, plus a blob on no epipolar line of the left ones.
  std::vector<MarkerBlob> left, right;
  for (const Vector3& p : points_E) left.push_back(matcher_blob_at(f.rig.project(Eye::kLeft, p)));
  for (std::size_t i : {2u, 0u, 1u}) {
    right.push_back(matcher_blob_at(f.rig.project(Eye::kRight, points_E[i])));
  }
  right.push_back(matcher_blob_at(left[0].centroid_px + cv::Point2d(0.0, 40.0)));
  std::vector<PairCandidate> pairs;
  f.matcher.candidate_pairs(left, right, pairs);
  // The three true pairs are there (two points at similar heights may also pair falsely).
  const std::array<int, 3> right_of_left = {1, 2, 0};
  for (std::size_t i = 0; i < 3; ++i) {
    INFO("point " << i);
    const auto it = std::find_if(pairs.begin(), pairs.end(), [&](const PairCandidate& p) {
      return p.left == static_cast<int>(i) && p.right == right_of_left[i];
    });
    REQUIRE(it != pairs.end());
    CHECK(it->epipolar_px < 0.01);
    CHECK((it->p_E - points_E[i]).norm() < 1e-5);
  }
  for (const PairCandidate& p : pairs) CHECK(p.right != 3);
  for (std::size_t i = 1; i < pairs.size(); ++i) {
    CHECK(pairs[i - 1].epipolar_px <= pairs[i].epipolar_px);
  }

  std::vector<MatchedPair> matched;
  f.matcher.triangulate({left[0].centroid_px, left[0].centroid_px},
                        {right[1].centroid_px, right[3].centroid_px}, matched);
  REQUIRE(matched.size() == 2);
  CHECK(matched[0].ok);
  CHECK((matched[0].p_E - points_E[0]).norm() < 1e-5);
  CHECK_FALSE(matched[1].ok);  // 40 px off the epipolar line
  CHECK(matched[1].epipolar_px > f.config.epipolar_tolerance_px);
}

TEST_CASE("the stereo matcher caps the candidate pairs", "[vision][stereo_matcher]") {
  MatcherFixture f;
  // A row of points at one height pairs every left blob with every right blob.
  std::vector<MarkerBlob> left, right;
  for (int i = 0; i < 8; ++i) {
    const Vector3 p(-0.012 + 0.003 * i, 0.0, 0.08);
    left.push_back(matcher_blob_at(f.rig.project(Eye::kLeft, p)));
    right.push_back(matcher_blob_at(f.rig.project(Eye::kRight, p)));
  }
  std::vector<PairCandidate> pairs;
  f.matcher.candidate_pairs(left, right, pairs);
  CHECK(pairs.size() <= StereoMatcher::kMaxPairCandidates);
  CHECK(pairs.size() >= 8);
}

TEST_CASE("a band clearly shorter in one eye than in the other and than lately is partly hidden",
          "[vision][stereo_matcher]") {
  MatcherFixture f;  // truncation_length_ratio 0.9
  // Equal lengths, or within the ratio: whole.
  CHECK_FALSE(f.matcher.partly_hidden_eye(20.0, 20.0, 20.0, 20.0).has_value());
  CHECK_FALSE(f.matcher.partly_hidden_eye(19.0, 20.0, 20.0, 20.0).has_value());
  // Shorter in the right eye than in the left and than the right eye saw it: right.
  CHECK(f.matcher.partly_hidden_eye(20.0, 12.0, 20.0, 20.0) == Eye::kRight);
  CHECK(f.matcher.partly_hidden_eye(12.0, 20.0, 20.0, 20.0) == Eye::kLeft);
  // Shorter than in the other eye but as long as this eye has seen it lately (foreshortened):
  // whole.
  CHECK_FALSE(f.matcher.partly_hidden_eye(20.0, 12.0, 20.0, 12.5).has_value());
  // Nothing remembered: never flagged.
  CHECK_FALSE(f.matcher.partly_hidden_eye(20.0, 12.0, 20.0, 0.0).has_value());
  // A ratio of 0 disables the test.
  MarkerTrackerConfig off;
  off.truncation_length_ratio = 0.0;
  const StereoMatcher no_truncation(f.rig, f.triangulator, off);
  CHECK_FALSE(no_truncation.partly_hidden_eye(20.0, 2.0, 20.0, 20.0).has_value());
}

}  // namespace needlepick
