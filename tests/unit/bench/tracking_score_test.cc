// The tracking benchmark's scoring against the truth, on hand-made frames: when a marker counts
// as hidden, how reappearances are counted as recovered, and which detections are correct.
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "bench/peer_tracker.h"
#include "bench/tracking_score.h"

namespace needlepick::bench {
namespace {

/// A frame with the markers 9 mm apart at 80 mm depth, all visible.
FrameTruth clear_frame(std::int64_t index) {
  FrameTruth t;
  t.index = index;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    t.p_E_markers[i] = Vector3(0.009 * static_cast<double>(i), 0.0, 0.08);
  }
  return t;
}

Markers3d measured_at_truth(const FrameTruth& truth) {
  Markers3d markers{};
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    markers[i].valid = true;
    markers[i].p_E = truth.p_E_markers[i];
  }
  return markers;
}

}  // namespace

TEST_CASE("frame_truth hides a marker seen by less than half its band in either eye",
          "[bench][score]") {
  sim_world::RenderTruth truth;
  truth.frame_index = 7;
  truth.needle_present = true;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    truth.eyes[0].marker_visibility[i] = 1.0;
    truth.eyes[1].marker_visibility[i] = 1.0;
  }
  truth.eyes[1].marker_visibility[0] = 0.4;  // tip: hidden in the right eye
  truth.eyes[0].marker_visibility[1] = 0.9;  // middle: partly hidden in the left eye

  FrameTruth t = frame_truth(truth);
  CHECK(t.index == 7);
  CHECK(t.hidden[0]);
  CHECK_FALSE(t.partly_hidden[0]);
  CHECK_FALSE(t.hidden[1]);
  CHECK(t.partly_hidden[1]);
  CHECK_FALSE(t.hidden[2]);
  CHECK_FALSE(t.partly_hidden[2]);
  CHECK(t.any_hidden);

  truth.eyes[1].marker_visibility[0] = 1.0;
  truth.eyes[0].marker_visibility[1] = 1.0;
  CHECK_FALSE(frame_truth(truth).any_hidden);
  truth.needle_present = false;
  t = frame_truth(truth);
  CHECK((t.hidden[0] && t.hidden[1] && t.hidden[2]));
}

TEST_CASE("recovery counts frames from a reappearance to the first correct detection",
          "[bench][score]") {
  RecoveryCounter r;
  r.add(0, false, true);
  r.add(1, true, false);   // hidden
  r.add(2, false, false);  // reappears, not found yet
  r.add(3, false, false);
  r.add(4, false, true);  // found two frames after reappearing
  r.add(5, true, false);
  r.add(6, false, false);  // reappears ...
  r.add(7, true, false);   // ... and is hidden again before being found: not recovered
  r.add(8, false, true);   // found on the frame it reappears
  r.add(9, true, false);
  r.add(10, false, false);  // the sequence ends before it is found: not recovered
  const nlohmann::json j = r.report();
  CHECK(j["events"] == 4);
  CHECK(j["count"] == 2);
  CHECK(j["not_recovered"] == 2);
  CHECK(j["within_2_frames"] == 2);
  CHECK(j["mean"].get<double>() == Approx(1.0));
  CHECK(j["max"].get<double>() == Approx(2.0));
}

TEST_CASE("summary scales the samples and says null without any", "[bench][score]") {
  const nlohmann::json j = summary({1.0, 2.0, 3.0, 4.0}, 10.0);
  CHECK(j["count"] == 4);
  CHECK(j["mean"].get<double>() == Approx(25.0));
  CHECK(j["median"].get<double>() == Approx(25.0));
  CHECK(j["max"].get<double>() == Approx(40.0));
  CHECK(j["p95"].get<double>() == Approx(38.5));
  const nlohmann::json empty = summary({}, 1.0);
  CHECK(empty["count"] == 0);
  // NaN, which the report's JSON writes as null.
  CHECK(std::isnan(empty["mean"].get<double>()));
  CHECK(std::isnan(empty["max"].get<double>()));
  CHECK(empty.dump().find("\"mean\":null") != std::string::npos);
  CHECK(fraction(1, 4) == Approx(0.25));
  CHECK(std::isnan(fraction(0, 0)));
}

TEST_CASE("a detection is correct within 2 mm and a wrong one is counted", "[bench][score]") {
  const NeedleModel model;
  MethodScore score;
  const NeedleEstimate lost;

  const FrameTruth first = clear_frame(1);
  score.add(first, model, measured_at_truth(first), lost, 0.01);

  const FrameTruth second = clear_frame(2);
  Markers3d off = measured_at_truth(second);
  off[2].p_E += Vector3(0.0, 0.003, 0.0);  // the tail 3 mm off: found, but not correct
  score.add(second, model, off, lost, 0.03);

  FrameTruth third = clear_frame(3);
  third.hidden[0] = third.any_hidden = true;
  Markers3d partial = measured_at_truth(third);
  partial[0].valid = false;
  partial[1].p_E += Vector3(0.0, 0.0, 0.001);  // 1 mm: still correct
  score.add(third, model, partial, lost, 0.04);

  const nlohmann::json j = score.report();
  CHECK(j["detected_fraction"].get<double>() == Approx(2.0 / 3.0));
  CHECK(j["correct_fraction"].get<double>() == Approx(1.0 / 3.0));
  CHECK(j["detected_fraction_unoccluded"].get<double>() == Approx(1.0));
  CHECK(j["wrong_marker_detections"] == 1);
  CHECK(j["marker_error_mm"]["count"] == 8);
  CHECK(j["marker_error_mm"]["max"].get<double>() == Approx(3.0));
  CHECK(j["markers"]["tail"]["detected"] == 3);
  CHECK(j["markers"]["tail"]["correct"] == 2);
  CHECK(j["markers"]["tip"]["detected"] == 2);
  // The needle was never tracked: nothing is fully tracked and there is no pose error.
  CHECK(j["needle_tracked_fraction"].get<double>() == Approx(0.0));
  CHECK(j["fully_tracked_fraction"].get<double>() == Approx(0.0));
  CHECK(j["needle_states"]["lost"] == 3);
  CHECK(j["needle_position_error_mm"]["count"] == 0);
  CHECK(j["by_hidden_markers"][0]["frames"] == 2);
  CHECK(j["by_hidden_markers"][1]["frames"] == 1);
  CHECK(j["by_hidden_markers"][0]["all_markers_found"] == 2);
  CHECK(j["latency_ms"]["max"].get<double>() == Approx(40.0));
  CHECK(j["latency_ms_occluded_frames"]["count"] == 1);
  CHECK(score.pairs_per_s() == Approx(3.0 / 0.08));
}

TEST_CASE("a tracked needle whose pose implies the hidden marker counts as fully tracked",
          "[bench][score]") {
  const NeedleModel model;
  FrameTruth truth = clear_frame(1);
  NeedleEstimate needle;
  needle.state = NeedleTrackState::kPartial;
  needle.X_EN = Pose::Identity();
  needle.X_EN.translation() = Vector3(0.0, 0.0, 0.08);
  truth.X_EN = needle.X_EN;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    truth.p_E_markers[i] = needle.X_EN * model.marker_N(kAllMarkers[i]);
  }
  truth.hidden[0] = truth.any_hidden = true;
  Markers3d markers = measured_at_truth(truth);
  markers[0].valid = false;

  MethodScore score;
  score.add(truth, model, markers, needle, 0.01);
  nlohmann::json j = score.report();
  CHECK(j["fully_tracked_fraction"].get<double>() == Approx(1.0));
  CHECK(j["fully_tracked_fraction_occluded"].get<double>() == Approx(1.0));
  CHECK(j["needle_position_error_mm"]["max"].get<double>() == Approx(0.0).margin(1e-9));
  CHECK(j["needle_states"]["partial"] == 1);

  // The same frame with the pose 3 mm off: the implied tip is wrong, so not fully tracked.
  needle.X_EN.translation() += Vector3(0.003, 0.0, 0.0);
  MethodScore off;
  off.add(truth, model, markers, needle, 0.01);
  j = off.report();
  CHECK(j["fully_tracked_fraction"].get<double>() == Approx(0.0));
  CHECK(j["needle_position_error_mm"]["max"].get<double>() == Approx(3.0));
}

TEST_CASE("a peer's box centre follows OpenCV's pixel convention", "[bench][peer]") {
  CHECK(box_centre(cv::Rect(10, 20, 5, 3)) == cv::Point2d(12.0, 21.0));
  CHECK(box_centre(cv::Rect(0, 0, 4, 4)) == cv::Point2d(1.5, 1.5));
  CHECK(default_peer_box_px("kcf") == 48.0);
  CHECK(default_peer_box_px("csrt") == 8.0);
  CHECK_THROWS_AS(make_peer_tracker("goturn"), std::invalid_argument);
  CHECK_FALSE(make_peer_tracker("csrt").empty());
}

}  // namespace needlepick::bench
