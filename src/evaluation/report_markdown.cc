// report.md: the summary, approach-error, Table I and per-trial tables, and the fault campaign.
#include "evaluation/report.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "evaluation/report_parts.h"

namespace needlepick::evaluation {
namespace {

using namespace report;

std::string md_cell(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '|') {
      out += "\\|";
    } else if (c == '\n' || c == '\r') {
      out += ' ';
    } else {
      out += c;
    }
  }
  return out;
}

/// Text from the results (a trial's reason): '<' would open inline HTML, so that a reason such as
/// "<30 s>" would vanish, and '&' an entity.
std::string md_text(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '<') {
      out += "&lt;";
    } else if (c == '>') {
      out += "&gt;";
    } else if (c == '&') {
      out += "&amp;";
    } else {
      out += c;
    }
  }
  return out;
}

void md_row(std::ostringstream& md, const std::vector<std::string>& cells) {
  md << '|';
  for (const auto& c : cells) md << ' ' << md_cell(c) << " |";
  md << '\n';
}

/// The header row and the rule; the first `text_columns` are left-aligned, numbers right.
void md_header(std::ostringstream& md, const std::vector<std::string>& cells,
               std::size_t text_columns = 1) {
  md_row(md, cells);
  md << '|';
  for (std::size_t i = 0; i < cells.size(); ++i) md << (i < text_columns ? " --- |" : " ---: |");
  md << '\n';
}

// ---------------------------------------------------------------------------------------------
// report.md

/// The paper's figures (D'Ettorre et al. ICRA 2018): the results' "paper" object if present.
json paper_of(const json& results) {
  if (results.contains("paper") && results["paper"].is_object()) return results["paper"];
  return {{"trials", 40},
          {"grasped", 32},
          {"missed_near", 3},
          {"missed_far", 5},
          {"missed_beyond_20mm", 5},
          {"path_error_mm", {{"mean", 3.2}}},
          {"task_time_s", {{"mean", 8.0}}}};
}

/// One row of the summary table: where its figure is in a results object, and the goal.
struct SummaryRow {
  enum Kind { kCount, kMean, kInteger, kNumber };
  const char* label;
  Kind kind;
  const char* key;
  const char* goal;
};

constexpr SummaryRow kSummaryRows[] = {
    {"grasped/N", SummaryRow::kCount, "grasped", "\u2265 39/40 (\u2265 97.5 %)"},
    {"suture-ready/N", SummaryRow::kCount, "suture_ready", "\u2265 90 %"},
    {"missed < 4 mm", SummaryRow::kCount, "missed_near", "\u2013"},
    {"missed \u2265 4 mm", SummaryRow::kCount, "missed_far", "0 (no far misses)"},
    {"missed > 20 mm (the paper's failures)", SummaryRow::kCount, "missed_beyond_20mm", "0"},
    {"aborted", SummaryRow::kCount, "aborted", "\u2013"},
    {"grasp error mean (mm)", SummaryRow::kMean, "grasp_error_mm", "\u2264 1 mm"},
    {"path error mean (mm)", SummaryRow::kMean, "path_error_mm", "\u2264 1 mm"},
    {"Table I error mean (mm): FK of the measured joints vs the plan", SummaryRow::kMean,
     "table1_error_mm", "\u2013"},
    {"task time mean (s)", SummaryRow::kMean, "task_time_s", "\u2264 4 s"},
    {"unsafe events", SummaryRow::kInteger, "unsafe_events", "\u2013"},
    {"wall time (s)", SummaryRow::kNumber, "wall_time_s", "\u2013"},
};

std::string summary_cell(const SummaryRow& row, const json& results) {
  switch (row.kind) {
    case SummaryRow::kCount:
      return count_of(number_at(results, {row.key}), number_at(results, {"trials"}));
    case SummaryRow::kMean:
      return fixed(number_at(results, {row.key, "mean"}));
    case SummaryRow::kInteger:
      return integer(number_at(results, {row.key}));
    case SummaryRow::kNumber:
      break;
  }
  return fixed(number_at(results, {row.key}));
}

void summary_table(std::ostringstream& md, const std::vector<Mode>& modes, const json& paper) {
  std::vector<std::string> header{"metric"};
  for (const Mode& m : modes) header.push_back(m.ours ? "ours (" + m.name + ")" : m.name);
  header.insert(header.end(), {"paper (D'Ettorre 2018)", "goal"});
  md_header(md, header);

  for (const SummaryRow& row : kSummaryRows) {
    std::vector<std::string> cells{row.label};
    for (const Mode& m : modes) cells.push_back(summary_cell(row, *m.results));
    cells.push_back(summary_cell(row, paper));
    cells.push_back(row.goal);
    md_row(md, cells);
  }
}

void approach_table(std::ostringstream& md, const std::vector<Mode>& modes) {
  md_header(md, {"axis", "run", "n", "mean", "median", "p25", "p75", "min", "max"}, 2);
  for (std::size_t axis = 0; axis < kAxes.size(); ++axis) {
    for (const Mode& m : modes) {
      const auto box = approach_box(m, axis);
      if (!box) {
        md_row(md, {kAxes[axis], m.loop, "0", std::string(kNoData), std::string(kNoData),
                    std::string(kNoData), std::string(kNoData), std::string(kNoData),
                    std::string(kNoData)});
        continue;
      }
      md_row(md, {kAxes[axis], m.loop, box->count > 0 ? std::to_string(box->count) : kNoData.data(),
                  fixed(box->mean), fixed(box->median), fixed(box->p25), fixed(box->p75),
                  fixed(box->min), fixed(box->max)});
    }
  }
  for (const Mode& m : modes) {
    const json& r = *m.results;
    md_row(md, {"norm", m.loop, "", fixed(number_at(r, {"approach_error_mm", "norm", "mean"})),
                fixed(number_at(r, {"approach_error_mm", "norm", "median"})), "", "", "",
                fixed(number_at(r, {"approach_error_mm", "norm", "max"}))});
  }
}

void table_one(std::ostringstream& md, const Mode& mode) {
  md_header(md, {"repetition", "ideal x, y, z (mm)", "reached x, y, z (mm)", "error (mm)",
                 "paper's Table I: ideal in R (mm)", "FK reached in R (mm)", "Table I error (mm)"});
  const json& trials = trials_of(mode);
  const std::size_t n = std::min(kTableOneRepetitions, trials.size());
  std::vector<double> errors, table1;
  for (std::size_t i = 0; i < n; ++i) {
    const json& t = trials[i];
    const auto error = number_at(t, {"path_error_mm"});
    if (error) errors.push_back(*error);
    const auto t1 = number_at(t, {"table1_error_mm"});
    if (t1) table1.push_back(*t1);
    md_row(md, {std::to_string(i + 1), xyz(t, "ideal_W_mm"), xyz(t, "reached_W_mm"), fixed(error),
                xyz(t, "table1_ideal_R_mm"), xyz(t, "table1_reached_R_mm"), fixed(t1)});
  }
  md_row(md, {"mean", "", "", fixed(mean_if_any(errors)), "", "", fixed(mean_if_any(table1))});
}

void trial_table(std::ostringstream& md, const Mode& mode) {
  md_header(md,
            {"trial", "outcome", "reason", "task time (s)", "grasp error (mm)", "path error (mm)"},
            3);
  for (const json& t : trials_of(mode)) {
    md_row(md, {integer(number_at(t, {"trial"})), md_text(string_at(t, "outcome")),
                md_text(string_at(t, "reason")), fixed(number_at(t, {"task_time_s"})),
                fixed(number_at(t, {"grasp_error_mm"})), fixed(number_at(t, {"path_error_mm"}))});
  }
}

// The fault campaign (`--faults`): one row per kind, then each kind's non-grasped trials.
void fault_section(std::ostringstream& md, const json& results) {
  if (!results.contains("faults") || !results["faults"].is_object()) return;
  md << "\n## Fault injection\n\n"
        "Each fault kind ran the same trials with the fault injected (tool loop on; see "
        "src/evaluation/fault_injection.h). *Required* is what the controller must do: grasp "
        "through a recoverable fault and return (DONE), or else grasp or hold safely "
        "(ABORTED/FAULT with a "
        "reason, the tool tip then still to 0.5 mm). *Met* counts trials that did what was "
        "required with no unsafe event.\n\n"
        "| fault | required | trials | grasped | suture-ready | held safely | unsafe events | "
        "met | task time mean (s) | reasons |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|\n";
  for (const auto& [name, f] : results["faults"].items()) {
    std::string reasons;
    if (f.contains("reasons") && f["reasons"].is_object()) {
      for (const auto& [reason, count] : f["reasons"].items()) {
        if (!reasons.empty()) reasons += ", ";
        reasons += reason + " " + count.dump();
      }
    }
    md << "| " << md_cell(name) << " | " << md_cell(string_at(f, "required")) << " | "
       << integer(number_at(f, {"trials"})) << " | " << integer(number_at(f, {"grasped"})) << " | "
       << integer(number_at(f, {"suture_ready"})) << " | " << integer(number_at(f, {"held_safely"}))
       << " | " << integer(number_at(f, {"unsafe_events"})) << " | "
       << integer(number_at(f, {"met"})) << " | " << fixed(number_at(f, {"task_time_s", "mean"}))
       << " | " << md_cell(reasons) << " |\n";
  }
  for (const auto& [name, f] : results["faults"].items()) {
    if (!f.contains("trial_results") || !f["trial_results"].is_array()) continue;
    bool header = false;
    for (const json& t : f["trial_results"]) {
      if (t.value("outcome", "") == "suture_ready" || t.value("outcome", "") == "grasped") {
        continue;
      }
      if (!header) {
        md << "\n### " << md_text(name) << ": trials not grasped\n\n"
           << "| trial | outcome | reason | final state | held safely | schedule |\n"
              "|---:|---|---|---|---|---|\n";
        header = true;
      }
      md << "| " << integer(number_at(t, {"trial"})) << " | " << md_cell(string_at(t, "outcome"))
         << " | " << md_cell(string_at(t, "reason")) << " | "
         << md_cell(string_at(t, "final_state")) << " | "
         << (t.value("held_safely", false) ? "yes" : "no") << " | "
         << md_cell(string_at(t, "fault_schedule")) << " |\n";
    }
  }
}

}  // namespace

std::string report_markdown(const json& results) {
  const auto modes = modes_of(results);
  const json paper = paper_of(results);
  const json& on = results;
  std::ostringstream md;
  md << "# Autonomous needle pick-up: evaluation report\n\n";
  md << "Autonomous pick-up of a suturing needle with the simulated dVRK, reproducing the protocol "
        "of D'Ettorre et al., ICRA 2018 (32 of 40 grasps, 3.2 mm mean path error, 8 s task). "
     << integer(number_at(on, {"trials"})) << " trials were run from seed "
     << (on.contains("seed") && on["seed"].is_number() ? on["seed"].dump()  // u64: exact
                                                       : std::string(kNoData))
     << ", with the tool loop (the tool tip's position, seen by the cameras, corrects its "
        "kinematic position online) "
     << (modes.size() > 1 && modes[1].ours ? "on and off" : modes[0].loop)
     << (modes.back().ours ? std::string()
                           : ", and, on the same trial seeds, the methods of config/evaluation/"
                             "methods.json named by --methods (the paper's: its pipeline as "
                             "published, on the same simulated world)")
     << ". A trial is *grasped* when the needle is held at the end (this includes *suture-ready*), "
        "*missed* when the jaws closed without holding it (near or far: miss distance below or at "
        "least 4 mm), and *aborted* when it ended without closing the jaws (abort, fault or "
        "timeout). The path error compares the true tool tip reached in the world frame W with "
        "the plan applied to the true needle (end to end); the paper's own Table I quantity, FK "
        "of the measured joints against the planned tip in R, sees neither the arm's kinematic "
        "error nor perception's and is reported beside it. "
     << kNoData
     << " marks a statistic without samples or a figure the paper does not report; "
        "lengths are in mm and times in s.\n\n";

  md << "## Summary\n\n";
  summary_table(md, modes, paper);

  md << "\n## Approach error per axis\n\n"
        "Signed approach error in W per axis, over the trials' samples (mm).\n\n";
  approach_table(md, modes);
  md << "\n![approach error](approach_error.svg)\n";

  md << "\n## Path-planning repetitions (Table I format)\n";
  for (const Mode& m : modes) {
    md << "\n### " << m.name << "\n\n";
    table_one(md, m);
  }

  md << "\n## Per-trial results\n";
  for (const Mode& m : modes) {
    md << "\n### " << m.name << "\n\n";
    trial_table(md, m);
  }
  md << "\n![grasp error](grasp_error.svg)\n";
  fault_section(md, results);
  return md.str();
}

}  // namespace needlepick::evaluation
