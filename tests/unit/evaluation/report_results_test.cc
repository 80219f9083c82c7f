// parse_report_results: the typed summary the report's Markdown and plots are written from.
#include <catch2/catch.hpp>
#include <limits>
#include <string>

#include "evaluation/report_parts.h"

using needlepick::evaluation::report::parse_report_results;
using needlepick::evaluation::report::ReportResults;
using nlohmann::json;

namespace {

json fixture_trial(int i, const char* outcome, json approach) {
  return {{"trial", i},
          {"outcome", outcome},
          {"reason", "because"},
          {"task_time_s", 3.5},
          {"grasp_error_mm", 0.5 + i},
          {"path_error_mm", nullptr},
          {"approach_error_mm", approach},
          {"ideal_W_mm", {1.0, 2.0, 3.0}},
          {"reached_W_mm", {1.0, nullptr}}};
}

json fixture_mode(int grasped) {
  return {{"trials", 2},
          {"grasped", grasped},
          {"grasp_error_mm", {{"mean", 1.0}}},
          {"task_time_s", {{"mean", std::numeric_limits<double>::quiet_NaN()}}},
          {"approach_error_mm",
           {{"x", {{"min", -1.0}, {"p25", 0.0}, {"median", 0.5}, {"p75", 1.0}, {"max", 2.0}}},
            {"norm", {{"mean", 0.7}, {"median", 0.6}, {"max", nullptr}}}}},
          {"trial_results", json::array({fixture_trial(0, "grasped", {0.1, 0.2, 0.3}),
                                         fixture_trial(1, "missed_near", {0.3, nullptr, 0.5})})}};
}

std::string error_of(const json& results) {
  try {
    parse_report_results(results);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "no error";
}

}  // namespace

TEST_CASE("parse_report_results reads the modes in report order", "[evaluation]") {
  json r = fixture_mode(2);
  r["seed"] = 18446744073709551615ULL;
  r["tool_loop_off"] = fixture_mode(1);
  r["methods"] = {
      {"paper", fixture_mode(0)}, {"needlepick", fixture_mode(2)}, {"other", fixture_mode(1)}};
  const ReportResults parsed = parse_report_results(r);
  REQUIRE(parsed.modes.size() == 4);  // "needlepick" is the top level itself
  CHECK(parsed.modes[0].name == "tool loop on");
  CHECK(parsed.modes[0].loop == "on");
  CHECK(parsed.modes[0].ours);
  CHECK(parsed.modes[1].name == "tool loop off");
  CHECK(parsed.modes[1].figures.grasped == 1.0);
  CHECK(parsed.modes[2].name == "other method");  // methods in name order
  CHECK_FALSE(parsed.modes[2].ours);
  CHECK(parsed.modes[3].name == "paper's method, simulated");
  CHECK(parsed.modes[3].loop == "paper");
  CHECK(parsed.modes[3].colour != parsed.modes[2].colour);
  CHECK(parsed.seed == "18446744073709551615");  // a u64 stays exact
  CHECK_FALSE(parsed.faults);

  SECTION("the top level with the tool loop off is named so") {
    json off = fixture_mode(2);
    off["tool_loop"] = false;
    const ReportResults one = parse_report_results(off);
    REQUIRE(one.modes.size() == 1);
    CHECK(one.modes[0].name == "tool loop off");
    CHECK_FALSE(one.seed);
  }
}

TEST_CASE("parse_report_results keeps missing statistics missing", "[evaluation]") {
  const ReportResults parsed = parse_report_results(fixture_mode(2));
  const auto& m = parsed.modes.at(0);
  CHECK(m.figures.trials == 2.0);
  CHECK(m.figures.grasp_error_mean_mm == 1.0);
  CHECK_FALSE(m.figures.task_time_mean_s);  // NaN
  CHECK_FALSE(m.figures.suture_ready);      // absent
  REQUIRE(m.trials.size() == 2);
  const auto& t = m.trials[1];
  CHECK(t.trial == 1.0);
  CHECK(t.outcome == "missed_near");
  CHECK(t.grasp_error_mm == 1.5);
  CHECK_FALSE(t.path_error_mm);  // null
  CHECK(t.reached_W_mm[0] == 1.0);
  CHECK_FALSE(t.reached_W_mm[1]);  // null
  CHECK_FALSE(t.reached_W_mm[2]);  // beyond the array
  CHECK_FALSE(t.table1_ideal_R_mm[0]);
  // The box of x from its two samples, of y from its one, of z from the aggregate: none.
  REQUIRE(m.approach_box_mm[0]);
  CHECK(m.approach_box_mm[0]->count == 2);
  CHECK(m.approach_box_mm[0]->median == Approx(0.2));
  CHECK(m.approach_samples_mm[1].size() == 1);
  CHECK(m.approach_box_mm[2]->count == 2);
  CHECK(m.approach_norm_mm.mean == 0.7);
  CHECK_FALSE(m.approach_norm_mm.max);
  // The paper's own figures unless the results carry theirs.
  CHECK(parsed.paper.grasped == 32.0);
  CHECK_FALSE(parsed.paper.suture_ready);

  SECTION("without samples the aggregates give the box") {
    json r = fixture_mode(2);
    for (auto& tr : r["trial_results"]) tr["approach_error_mm"] = nullptr;
    r["paper"] = {{"trials", 10}, {"grasped", 9}};
    const ReportResults aggregates = parse_report_results(r);
    const auto& x = aggregates.modes.at(0).approach_box_mm[0];
    REQUIRE(x);
    CHECK(x->count == 0);
    CHECK(x->max == 2.0);
    CHECK_FALSE(x->mean);
    CHECK_FALSE(aggregates.modes.at(0).approach_box_mm[1]);
    CHECK(aggregates.paper.grasped == 9.0);
    CHECK_FALSE(aggregates.paper.missed_far);
  }
}

TEST_CASE("parse_report_results reads the fault campaign", "[evaluation]") {
  json r = fixture_mode(2);
  r["faults"] = {{"drop",
                  {{"required", "done"},
                   {"trials", 2},
                   {"met", 1},
                   {"reasons", {{"timeout", 1}, {"lost", 2}}},
                   {"trial_results",
                    json::array({{{"trial", 0}, {"outcome", "aborted"}, {"held_safely", true}},
                                 {{"trial", 1}, {"outcome", "grasped"}}})}}}};
  const ReportResults parsed = parse_report_results(r);
  REQUIRE(parsed.faults);
  REQUIRE(parsed.faults->size() == 1);
  const auto& f = parsed.faults->front();
  CHECK(f.name == "drop");
  CHECK(f.required == "done");
  CHECK(f.met == 1.0);
  CHECK_FALSE(f.grasped);
  REQUIRE(f.reasons.size() == 2);
  CHECK(f.reasons[0] == std::pair<std::string, std::string>("lost", "2"));
  REQUIRE(f.trial_results.size() == 2);
  CHECK(f.trial_results[0].held_safely);
  CHECK_FALSE(f.trial_results[1].held_safely);  // absent
  CHECK(f.trial_results[1].outcome == "grasped");
}

TEST_CASE("parse_report_results names a missing or mistyped field", "[evaluation]") {
  CHECK_THAT(error_of(json::array()), Catch::Contains("must be an object"));
  for (const char* field : {"trials", "trial_results", "approach_error_mm"}) {
    json r = fixture_mode(2);
    r.erase(field);
    CHECK(error_of(r) ==
          std::string("evaluation report: results lack the field \"") + field + "\"");
    r[field] = nullptr;
    CHECK_THAT(error_of(r), Catch::Contains("lack the field"));
  }
  json r = fixture_mode(2);
  r["trials"] = "2";
  CHECK(error_of(r) == "evaluation report: results field \"trials\" must be a number");
  r = fixture_mode(2);
  r["tool_loop_off"] = fixture_mode(1);
  r["tool_loop_off"]["approach_error_mm"] = json::array();
  CHECK(error_of(r) ==
        "evaluation report: results field \"tool_loop_off.approach_error_mm\" must be an object");
  r = fixture_mode(2);
  r["methods"] = {{"paper", 3}};
  CHECK(error_of(r) == "evaluation report: results field \"methods.paper\" must be an object");
  r = fixture_mode(2);
  r["faults"] = {{"drop", {{"trial_results", json::array({json::object(), {{"outcome", 1}}})}}}};
  CHECK(error_of(r) ==
        "evaluation report: results field \"faults.drop.trial_results[1].outcome\" must be a "
        "string");
  r["faults"]["drop"]["trial_results"][1] = {{"held_safely", "yes"}};
  CHECK(error_of(r) ==
        "evaluation report: results field \"faults.drop.trial_results[1].held_safely\" must be a "
        "boolean");
  r["faults"]["drop"]["trial_results"][1] = 7;
  CHECK(error_of(r) ==
        "evaluation report: results field \"faults.drop.trial_results[1]\" must be an object");
}
