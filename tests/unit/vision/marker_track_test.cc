#include <catch2/catch.hpp>
#include <cmath>

#include "vision/marker_track.h"

namespace needlepick {
namespace {

MarkerBlob track_blob_at(double x_px, double y_px, double length_px = 20.0) {
  MarkerBlob b;
  b.centroid_px = {x_px, y_px};
  b.area_px = 80.0;
  b.bbox = cv::Rect(static_cast<int>(x_px) - 10, static_cast<int>(y_px) - 3, 20, 6);
  b.greenness = 0.3;
  b.length_px = length_px;
  return b;
}

}  // namespace

TEST_CASE("a new marker track is neither initialised nor alive and predicts nothing",
          "[vision][marker_track]") {
  MarkerTrack t;
  t.predict(0.04);
  CHECK_FALSE(t.initialised());
  CHECK_FALSE(t.alive());
  t.miss();  // no state: nothing to coast on
  CHECK_FALSE(t.initialised());
}

TEST_CASE("a marker track follows a constant velocity and its window contains the prediction",
          "[vision][marker_track]") {
  MarkerTrack t;
  const double v_px_s = 250.0;  // 10 px per 40 ms frame
  t.update(track_blob_at(100.0, 200.0), false, false);
  REQUIRE(t.alive());
  CHECK(t.age_frames() == 0);
  for (int k = 1; k <= 20; ++k) {
    t.predict(0.04);
    const MarkerBlob b = track_blob_at(100.0 + v_px_s * 0.04 * k, 200.0);
    REQUIRE(t.continued_by(b, true));
    t.update(b, true, false);
  }
  CHECK(t.age_frames() == 20);
  t.predict(0.04);
  // After 20 frames the velocity is learnt: the prediction is the next position.
  CHECK(t.predicted_px().x == Approx(100.0 + v_px_s * 0.04 * 21).margin(0.5));
  CHECK(t.predicted_px().y == Approx(200.0).margin(0.5));
  const cv::Rect w = t.window(false);
  CHECK(w.contains(cv::Point(static_cast<int>(t.predicted_px().x), 200)));
  // Half the band's bounding box (10 px) + the 10 px margin + 4 σ, with σ of a few pixels.
  CHECK(w.width > 40);
  CHECK(w.width <= 2 * 120 + 1);
  CHECK(t.window(true).width == 2 * 120 + 1);
  CHECK(t.gate_px() >= 15.0);
  // A detection far outside the gate does not continue the track when the gate is checked.
  CHECK_FALSE(t.continued_by(track_blob_at(600.0, 200.0), true));
  CHECK(t.continued_by(track_blob_at(600.0, 200.0), false));
}

TEST_CASE("a marker track coasts max_coast_frames frames and is then lost",
          "[vision][marker_track]") {
  MarkerTrackerConfig config;
  config.max_coast_frames = 2;
  MarkerTrack t(config);
  t.update(track_blob_at(50.0, 60.0), false, false);
  const double sigma_seen = t.sigma_px();
  for (int k = 0; k < 2; ++k) {
    t.predict(0.04);
    t.miss();
    CHECK(t.alive());
  }
  CHECK(t.sigma_px() > sigma_seen);  // the uncertainty grows while coasting
  t.predict(0.04);
  t.miss();
  CHECK_FALSE(t.alive());
  CHECK(t.initialised());  // the state is kept for a grown search
  t.reset();
  CHECK_FALSE(t.initialised());
}

TEST_CASE(
    "a marker track's whole band length rises at once, decays slowly and ignores a "
    "partly hidden band",
    "[vision][marker_track]") {
  MarkerTrack t;
  t.update(track_blob_at(10.0, 10.0, 20.0), false, false);
  CHECK(t.whole_length_px() == 20.0);
  t.predict(0.04);
  t.update(track_blob_at(10.0, 10.0, 30.0), true, false);
  CHECK(t.whole_length_px() == 30.0);
  t.predict(0.04);
  t.update(track_blob_at(10.0, 10.0, 10.0), true, true);  // truncated: kept
  CHECK(t.whole_length_px() == 30.0);
  t.predict(0.04);
  t.update(track_blob_at(10.0, 10.0, 20.0), true, false);  // foreshortened: follows down
  CHECK(t.whole_length_px() == Approx(0.8 * 30.0 + 0.2 * 20.0));
  t.update(track_blob_at(10.0, 10.0, 5.0), false, false);  // restarted: taken as is
  CHECK(t.whole_length_px() == 5.0);
  CHECK(t.age_frames() == 0);
}

}  // namespace needlepick
