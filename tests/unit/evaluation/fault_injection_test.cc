// The evaluation's fault injection: fault lists, reproducible schedules, and what each
// camera fault does to the frames between the renderer and perception.
#include <catch2/catch.hpp>
#include <opencv2/core.hpp>

#include "evaluation/fault_injection.h"

using namespace needlepick;
using namespace needlepick::evaluation;

namespace {

constexpr Duration kPeriod = std::chrono::milliseconds(40);

sim_world::RenderTruth truth() {
  sim_world::RenderTruth t;
  t.needle_present = true;
  t.p_E_markers = {Vector3(-0.01, 0.0, 0.08), Vector3(0.0, -0.004, 0.08), Vector3(0.01, 0.0, 0.08)};
  for (auto& eye : t.eyes) {
    eye.marker_px = {cv::Point2d(200, 240), cv::Point2d(320, 200), cv::Point2d(440, 240)};
  }
  return t;
}

StereoFrame rendered(int i) {
  StereoFrame f;
  f.left = cv::Mat(480, 640, CV_8UC3, cv::Scalar(120, 160, 200));
  f.right = cv::Mat(480, 640, CV_8UC3, cv::Scalar(121, 161, 201));
  f.left.at<cv::Vec3b>(0, 0)[0] = static_cast<unsigned char>(i);  // frames differ
  f.right.at<cv::Vec3b>(0, 0)[0] = static_cast<unsigned char>(i);
  f.capture_stamp = kPeriod * i;
  f.left_source_stamp = f.right_source_stamp = f.capture_stamp;
  f.seq = static_cast<std::uint64_t>(i);
  f.left_index = f.right_index = i;
  return f;
}

/// Runs `frames` frames through `faults`; returns every delivered frame with its delivery time.
std::vector<std::pair<Timestamp, StereoFrame>> run(CameraFaults& faults, int frames) {
  std::vector<std::pair<Timestamp, StereoFrame>> out;
  const sim_world::RenderTruth t = truth();
  for (int i = 0; i < frames; ++i) {
    const StereoFrame f = rendered(i);
    for (const StereoFrame& d : faults.push(f, t, f.capture_stamp)) {
      out.emplace_back(f.capture_stamp, d);
    }
  }
  return out;
}

}  // namespace

TEST_CASE("fault lists: names, all, and errors naming the bad entry", "[evaluation][faults]") {
  CHECK(parse_fault_list("all").size() == kAllFaultKinds.size());
  const auto two = parse_fault_list("freeze,desync");
  REQUIRE(two.size() == 2);
  CHECK(two[0] == FaultKind::kFreeze);
  CHECK(two[1] == FaultKind::kDesync);
  for (FaultKind k : kAllFaultKinds) {
    CHECK(fault_kind_from_name(fault_kind_name(k)) == k);
  }
  CHECK_THROWS_WITH(parse_fault_list("freeze,melt"), Catch::Contains("\"melt\""));
  CHECK_THROWS_WITH(parse_fault_list("freeze,freeze"), Catch::Contains("twice"));
  CHECK_THROWS_WITH(parse_fault_list(""), Catch::Contains("unknown fault kind"));
  CHECK_THROWS_WITH(parse_fault_list("none"), Catch::Contains("unknown fault kind"));
  CHECK_FALSE(fault_is_recoverable(FaultKind::kMarkerLost));
  CHECK(fault_is_recoverable(FaultKind::kOcclusion));
}

TEST_CASE("fault schedules are reproducible from the seed and inside the window",
          "[evaluation][faults]") {
  for (FaultKind k :
       {FaultKind::kOcclusion, FaultKind::kFreeze, FaultKind::kLatency, FaultKind::kDesync}) {
    CameraFaults a(k, 7, from_seconds(1.0), from_seconds(3.0), kPeriod);
    CameraFaults b(k, 7, from_seconds(1.0), from_seconds(3.0), kPeriod);
    CameraFaults c(k, 8, from_seconds(1.0), from_seconds(3.0), kPeriod);
    INFO(fault_kind_name(k));
    CHECK(a.describe(Timestamp{0}) == b.describe(Timestamp{0}));
    CHECK(a.describe(Timestamp{0}) != c.describe(Timestamp{0}));
    REQUIRE_FALSE(a.episodes().empty());
    for (const FaultEpisode& e : a.episodes()) {
      CHECK(e.begin >= from_seconds(1.0));
      CHECK(e.begin <= from_seconds(3.0));
      CHECK(e.end > e.begin);
    }
  }
}

TEST_CASE("frame_drop loses about a fifth of the frames, the rest untouched",
          "[evaluation][faults]") {
  CameraFaults faults(FaultKind::kFrameDrop, 3, Timestamp{0}, from_seconds(1.0), kPeriod);
  const auto out = run(faults, 1000);
  CHECK(out.size() + faults.counters().dropped == 1000);
  CHECK(faults.counters().dropped > 150);
  CHECK(faults.counters().dropped < 250);
  for (const auto& [t, f] : out) CHECK(f.capture_stamp == t);
}

TEST_CASE("freeze repeats one image with fresh stamps for the episode", "[evaluation][faults]") {
  CameraFaults faults(FaultKind::kFreeze, 5, from_seconds(0.5), from_seconds(1.0), kPeriod);
  const FaultEpisode e = faults.episodes().at(0);
  CHECK(to_seconds(e.end - e.begin) >= 0.5);
  CHECK(to_seconds(e.end - e.begin) <= 2.0);
  const auto out = run(faults, 100);
  REQUIRE(out.size() == 100);
  const StereoFrame* first = nullptr;
  int repeats = 0;
  for (const auto& [t, f] : out) {
    CHECK(f.capture_stamp == t);  // stamps keep coming
    if (t < e.begin || t >= e.end) continue;
    if (first == nullptr) {
      first = &f;
      continue;
    }
    ++repeats;
    CHECK(cv::norm(f.left, first->left, cv::NORM_INF) == 0.0);
    CHECK(cv::norm(f.right, first->right, cv::NORM_INF) == 0.0);
  }
  CHECK(repeats > 0);
  CHECK(faults.counters().frozen == static_cast<std::uint64_t>(repeats));
}

TEST_CASE("latency delays frames in order, never reordering or losing one",
          "[evaluation][faults]") {
  CameraFaults faults(FaultKind::kLatency, 9, from_seconds(0.5), from_seconds(2.0), kPeriod);
  const auto out = run(faults, 150);
  std::uint64_t next_seq = 0;
  Duration max_delay{0};
  for (const auto& [t, f] : out) {
    CHECK(f.seq == next_seq++);
    CHECK(t >= f.capture_stamp);
    max_delay = std::max(max_delay, t - f.capture_stamp);
  }
  CHECK(faults.counters().delayed > 0);
  CHECK(to_seconds(max_delay) >= 0.06);
  CHECK(to_seconds(max_delay) <= 0.3 + 0.04 + 1e-9);
  // Only frames still queued at the end are missing.
  CHECK(out.size() + 10 >= 150);
}

TEST_CASE("desync makes the right eye lag with honest stamps", "[evaluation][faults]") {
  CameraFaults faults(FaultKind::kDesync, 4, from_seconds(0.5), from_seconds(1.5), kPeriod);
  const auto out = run(faults, 150);
  REQUIRE(out.size() == 150);
  int lagging = 0;
  for (const auto& [t, f] : out) {
    CHECK(f.left_source_stamp == t);
    if (f.right_source_stamp == f.left_source_stamp) continue;
    ++lagging;
    const auto lag = (f.left_source_stamp - f.right_source_stamp) / kPeriod;
    CHECK(lag >= 1);
    CHECK(lag <= 3);
    // The right image really is that older frame's.
    CHECK(f.right.at<cv::Vec3b>(0, 0)[0] == static_cast<unsigned char>(f.right_index));
  }
  CHECK(lagging > 0);
}

TEST_CASE("occlusion and marker_lost paint over the chosen markers only", "[evaluation][faults]") {
  CameraFaults lost(FaultKind::kMarkerLost, 2, Timestamp{0}, from_seconds(1.0), kPeriod);
  const unsigned mask = lost.episodes().at(0).marker_mask;
  const auto out = run(lost, 3);
  REQUIRE(out.size() == 3);
  const sim_world::RenderTruth t = truth();
  const StereoFrame clean = rendered(0);
  for (const auto& [stamp, f] : out) {
    for (std::size_t i = 0; i < 3; ++i) {
      const cv::Point2d p = t.eyes[0].marker_px[i];
      const cv::Vec3b px = f.left.at<cv::Vec3b>(static_cast<int>(p.y), static_cast<int>(p.x));
      const cv::Vec3b ref = clean.left.at<cv::Vec3b>(static_cast<int>(p.y), static_cast<int>(p.x));
      INFO("marker " << i << " mask " << mask);
      CHECK(((mask >> i) & 1u) == (px != ref ? 1u : 0u));
    }
  }
  CHECK(lost.counters().occluded == 3);
}
