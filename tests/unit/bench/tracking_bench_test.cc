// The tracking benchmark on short sequences: the report's shape and sanity, the occlusion
// script, and option validation (the command's usage errors:
// tests/unit/app/bench_command_test.cc). No timing assertions: throughput is
// a figure for docs/tracking.md, not a verdict.
#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "bench/tracking_bench.h"

namespace needlepick::bench {
namespace {

void check_finite_number(const nlohmann::json& j, const std::string& path) {
  INFO(path);
  REQUIRE(j.is_number());
  CHECK(std::isfinite(j.get<double>()));
}

void check_fraction(const nlohmann::json& j, const std::string& path) {
  check_finite_number(j, path);
  CHECK(j.get<double>() >= 0.0);
  CHECK(j.get<double>() <= 1.0);
}

/// The fields the report promises for one method (docs/tracking.md), present and finite.
void check_method(const nlohmann::json& m, const std::string& name, bool needle_and_latency) {
  check_finite_number(m.at("pairs_per_s"), name + ".pairs_per_s");
  CHECK(m["pairs_per_s"].get<double>() > 0.0);
  check_fraction(m.at("detected_fraction"), name + ".detected_fraction");
  check_fraction(m.at("correct_fraction"), name + ".correct_fraction");
  CHECK(m["correct_fraction"].get<double>() <= m["detected_fraction"].get<double>());
  check_fraction(m.at("needle_tracked_fraction"), name + ".needle_tracked_fraction");
  check_finite_number(m.at("marker_error_mm").at("mean"), name + ".marker_error_mm.mean");
  check_finite_number(m.at("marker_error_mm").at("p95"), name + ".marker_error_mm.p95");
  CHECK(m["marker_error_mm"]["mean"].get<double>() >= 0.0);
  CHECK(m["marker_error_mm"]["p95"].get<double>() >= m["marker_error_mm"]["median"].get<double>());
  if (needle_and_latency) {
    check_finite_number(m.at("needle_position_error_mm").at("mean"),
                        name + ".needle_position_error_mm.mean");
    check_finite_number(m.at("needle_normal_error_deg").at("mean"),
                        name + ".needle_normal_error_deg.mean");
    check_finite_number(m.at("latency_ms").at("median"), name + ".latency_ms.median");
    check_finite_number(m.at("latency_ms").at("p99"), name + ".latency_ms.p99");
    CHECK(m["latency_ms"]["p99"].get<double>() >= m["latency_ms"]["median"].get<double>());
  }
  for (const char* marker : {"tip", "middle", "tail"}) {
    INFO(name << " marker " << marker);
    REQUIRE(m.at("markers").contains(marker));
    CHECK(m["markers"][marker]["correct"].get<int>() <=
          m["markers"][marker]["detected"].get<int>());
  }
}

BenchTrackingOptions short_run(int frames, std::uint64_t seed) {
  BenchTrackingOptions o;
  o.frames = frames;
  o.seed = seed;
  return o;
}

}  // namespace

TEST_CASE("the benchmark reports every method on a sequence with occlusion episodes", "[bench]") {
  // 75 frames = 3 s: the first episode starts between 1 and 2 s, so it is always inside.
  // CSRT (~50 ms per marker and eye) gets its own shorter case below.
  BenchTrackingOptions o = short_run(75, 3);
  o.peers = {"kcf"};
  const nlohmann::json r = run_tracking_benchmark(o);
  INFO(r.dump(2));
  CHECK(r.at("frames") == 75);
  CHECK(r.at("resolution") == nlohmann::json({640, 480}));
  CHECK(r.at("evaluated_frames") == 74);
  check_method(r.at("ours"), "ours", true);
  REQUIRE(r.at("peers").size() == 1);
  check_method(r["peers"].at("kcf"), "kcf", false);
  check_finite_number(r.at("speed_ratio").at("ours_over_kcf"), "speed_ratio.ours_over_kcf");

  const nlohmann::json& occ = r.at("occlusion");
  CHECK(occ.at("enabled") == true);
  CHECK(occ.at("episodes").get<int>() >= 1);
  const int occluded = occ.at("frames_with_occlusion").get<int>();
  CHECK(occluded > 0);
  CHECK(occluded < 74);
  int by_count = 0;
  for (const auto& n : occ.at("frames_by_hidden_markers")) by_count += n.get<int>();
  CHECK(by_count == 74);
  CHECK(occ["frames_by_hidden_markers"][0].get<int>() == 74 - occluded);
  // Every method misses the hidden markers: no one detects all three on every frame.
  CHECK(r["ours"]["detected_fraction"].get<double>() < 1.0);
  // Our tracker still sees the needle through the episodes and recovers.
  CHECK(r["ours"]["needle_tracked_fraction"].get<double>() > 0.8);
  CHECK(r["ours"]["recovery_frames"]["events"].get<int>() >= 1);
  // Modes are counted for every scored frame.
  int modes = 0;
  for (const auto& [name, n] : r["ours"].at("search_modes").items()) modes += n.get<int>();
  CHECK(modes == 74);
}

TEST_CASE("without occlusion our tracker finds all markers accurately", "[bench]") {
  BenchTrackingOptions o = short_run(40, 2);
  o.occlusion = false;
  o.peers = {"kcf"};
  const nlohmann::json r = run_tracking_benchmark(o);
  INFO(r.dump(2));
  CHECK(r["occlusion"]["enabled"] == false);
  CHECK(r["occlusion"]["episodes"] == 0);
  CHECK(r["occlusion"]["frames_with_occlusion"] == 0);
  check_method(r["ours"], "ours", true);
  check_method(r["peers"]["kcf"], "kcf", false);
  CHECK_FALSE(r["peers"].contains("csrt"));
  const nlohmann::json& ours = r["ours"];
  // The shipped camera's JPEG (quality 80, 4:2:0) costs a marker now and then even in clear
  // view: 0.87 of these frames have all three (1.0 with JPEG off; docs/tracking.md).
  CHECK(ours["detected_fraction"].get<double>() >= 0.8);
  CHECK(ours["correct_fraction"].get<double>() >= 0.8);
  CHECK(ours["marker_error_mm"]["mean"].get<double>() < 1.0);
  CHECK(ours["marker_error_mm"]["p95"].get<double>() < 2.0);
  CHECK(ours["needle_position_error_mm"]["mean"].get<double>() < 2.0);
  CHECK(ours["needle_normal_error_deg"]["mean"].get<double>() < 10.0);
  // After the automatic initialisation the tracker runs in windows.
  CHECK(ours["search_modes"]["windowed"].get<int>() >
        ours["search_modes"]["full_search"].get<int>());
}

TEST_CASE("CSRT runs beside ours at another resolution", "[bench]") {
  BenchTrackingOptions o = short_run(8, 4);
  o.occlusion = false;
  o.peers = {"csrt"};
  o.resolution = {800, 600};
  const nlohmann::json r = run_tracking_benchmark(o);
  INFO(r.dump(2));
  CHECK(r["resolution"] == nlohmann::json({800, 600}));
  // The camera model is rescaled with the image: 500 px focal length at 640 px width.
  CHECK(r["camera"]["fx_px"].get<double>() == Approx(625.0));
  check_method(r["ours"], "ours", true);
  check_method(r["peers"]["csrt"], "csrt", false);
  CHECK(r["peers"]["csrt"]["initial_box_min_side_px"].get<double>() == Approx(10.0));
  check_finite_number(r["speed_ratio"]["ours_over_csrt"], "speed_ratio.ours_over_csrt");
  CHECK(r["ours"]["detected_fraction"].get<double>() >= 0.85);
}

TEST_CASE("the sequence is reproducible from its seed", "[bench]") {
  BenchTrackingOptions o = short_run(20, 5);
  o.peers = {};
  const nlohmann::json a = run_tracking_benchmark(o);
  const nlohmann::json b = run_tracking_benchmark(o);
  CHECK(a["occlusion"] == b["occlusion"]);
  CHECK(a["ours"]["marker_error_mm"] == b["ours"]["marker_error_mm"]);
  CHECK(a["ours"]["detected_fraction"] == b["ours"]["detected_fraction"]);
  CHECK(a["peers"].empty());
}

TEST_CASE(
    "bench tracking --frames-out writes one line per scored frame that agrees with the report",
    "[bench]") {
  BenchTrackingOptions o = short_run(40, 2);
  o.peers = {};
  const std::filesystem::path file =
      std::filesystem::temp_directory_path() / "needlepick_bench_frames_test.jsonl";
  o.frames_out = file;
  const nlohmann::json r = run_tracking_benchmark(o);
  std::ifstream in(file);
  std::string line;
  std::size_t lines = 0, lost = 0, hidden = 0;
  while (std::getline(in, line)) {
    const nlohmann::json f = nlohmann::json::parse(line);
    ++lines;
    CHECK(f["frame"].get<int>() == static_cast<int>(lines));
    REQUIRE(f["markers"].size() == 3);
    CHECK(f["view_deg"].get<double>() >= 0.0);
    CHECK(f["view_deg"].get<double>() <= 90.0);
    CHECK(f["wire_points"].get<std::size_t>() <= 48);
    lost += f["needle"] == "lost" ? 1 : 0;
    for (const nlohmann::json& m : f["markers"]) {
      hidden += m["hidden"].get<bool>() ? 1 : 0;
      if (!m["measured_mm"].is_null()) CHECK(m["measured_mm"].get<double>() >= 0.0);
      CHECK(m["visibility"].size() == 2);
    }
  }
  std::filesystem::remove(file);
  CHECK(lines == r["evaluated_frames"].get<std::size_t>());
  CHECK(lost == r["ours"]["needle_states"]["lost"].get<std::size_t>());
  std::size_t hidden_report = 0;
  for (const auto& [name, n] : r["occlusion"]["hidden_marker_frames"].items()) {
    hidden_report += n.get<std::size_t>();
  }
  CHECK(hidden == hidden_report);
  o.frames_out = "/nonexistent-dir/frames.jsonl";
  CHECK_THROWS_WITH(run_tracking_benchmark(o), Catch::Contains("frames-out"));
}

TEST_CASE("bad benchmark options are rejected naming the field", "[bench]") {
  BenchTrackingOptions o;
  SECTION("frames") {
    o.frames = 1;
    CHECK_THROWS_WITH(validate(o), Catch::Contains("frames"));
  }
  SECTION("resolution too small") {
    o.resolution = {100, 100};
    CHECK_THROWS_WITH(validate(o), Catch::Contains("resolution"));
  }
  SECTION("resolution too large") {
    o.resolution = {3840, 2160};
    CHECK_THROWS_WITH(validate(o), Catch::Contains("resolution"));
  }
  SECTION("unknown peer") {
    o.peers = {"csrt", "mil"};
    CHECK_THROWS_WITH(validate(o), Catch::Contains("peers") && Catch::Contains("mil"));
  }
  SECTION("repeated peer") {
    o.peers = {"kcf", "kcf"};
    CHECK_THROWS_WITH(validate(o), Catch::Contains("twice"));
  }
  SECTION("threads") {
    o.threads = 0;
    CHECK_THROWS_WITH(validate(o), Catch::Contains("threads"));
  }
  SECTION("peer box") {
    o.peer_box_px = 2.0;
    CHECK_THROWS_WITH(validate(o), Catch::Contains("peer-box-px"));
  }
  SECTION("the benchmark itself validates") {
    o.frames = 0;
    CHECK_THROWS_AS(run_tracking_benchmark(o), std::invalid_argument);
  }
  o = BenchTrackingOptions();
  CHECK_NOTHROW(validate(o));
}

}  // namespace needlepick::bench
