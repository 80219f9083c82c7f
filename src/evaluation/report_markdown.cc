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

/// One row of the summary table: its figure in ReportFigures, and the goal.
struct SummaryRow {
  enum Kind { kCount, kFixed, kInteger };
  const char* label;
  Kind kind;
  std::optional<double> ReportFigures::*figure;
  const char* goal;
};

constexpr SummaryRow kSummaryRows[] = {
    {"grasped/N", SummaryRow::kCount, &ReportFigures::grasped, "\u2265 39/40 (\u2265 97.5 %)"},
    {"suture-ready/N", SummaryRow::kCount, &ReportFigures::suture_ready, "\u2265 90 %"},
    {"missed < 4 mm", SummaryRow::kCount, &ReportFigures::missed_near, "\u2013"},
    {"missed \u2265 4 mm", SummaryRow::kCount, &ReportFigures::missed_far, "0 (no far misses)"},
    {"missed > 20 mm (the paper's failures)", SummaryRow::kCount,
     &ReportFigures::missed_beyond_20mm, "0"},
    {"aborted", SummaryRow::kCount, &ReportFigures::aborted, "\u2013"},
    {"grasp error mean (mm)", SummaryRow::kFixed, &ReportFigures::grasp_error_mean_mm,
     "\u2264 1 mm"},
    {"path error mean (mm)", SummaryRow::kFixed, &ReportFigures::path_error_mean_mm, "\u2264 1 mm"},
    {"Table I error mean (mm): FK of the measured joints vs the plan", SummaryRow::kFixed,
     &ReportFigures::table1_error_mean_mm, "\u2013"},
    {"task time mean (s)", SummaryRow::kFixed, &ReportFigures::task_time_mean_s, "\u2264 4 s"},
    {"unsafe events", SummaryRow::kInteger, &ReportFigures::unsafe_events, "\u2013"},
    {"wall time (s)", SummaryRow::kFixed, &ReportFigures::wall_time_s, "\u2013"},
};

std::string summary_cell(const SummaryRow& row, const ReportFigures& figures) {
  const std::optional<double>& figure = figures.*row.figure;
  switch (row.kind) {
    case SummaryRow::kCount:
      return count_of(figure, figures.trials);
    case SummaryRow::kInteger:
      return integer(figure);
    case SummaryRow::kFixed:
      break;
  }
  return fixed(figure);
}

void summary_table(std::ostringstream& md, const std::vector<ReportMode>& modes,
                   const ReportFigures& paper) {
  std::vector<std::string> header{"metric"};
  for (const ReportMode& m : modes) header.push_back(m.ours ? "ours (" + m.name + ")" : m.name);
  header.insert(header.end(), {"paper (D'Ettorre 2018)", "goal"});
  md_header(md, header);

  for (const SummaryRow& row : kSummaryRows) {
    std::vector<std::string> cells{row.label};
    for (const ReportMode& m : modes) cells.push_back(summary_cell(row, m.figures));
    cells.push_back(summary_cell(row, paper));
    cells.push_back(row.goal);
    md_row(md, cells);
  }
}

void approach_table(std::ostringstream& md, const std::vector<ReportMode>& modes) {
  md_header(md, {"axis", "run", "n", "mean", "median", "p25", "p75", "min", "max"}, 2);
  for (std::size_t axis = 0; axis < kAxes.size(); ++axis) {
    for (const ReportMode& m : modes) {
      const auto& box = m.approach_box_mm[axis];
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
  for (const ReportMode& m : modes) {
    const NormStats& norm = m.approach_norm_mm;
    md_row(md,
           {"norm", m.loop, "", fixed(norm.mean), fixed(norm.median), "", "", "", fixed(norm.max)});
  }
}

void table_one(std::ostringstream& md, const ReportMode& mode) {
  md_header(md, {"repetition", "ideal x, y, z (mm)", "reached x, y, z (mm)", "error (mm)",
                 "paper's Table I: ideal in R (mm)", "FK reached in R (mm)", "Table I error (mm)"});
  const std::size_t n = std::min(kTableOneRepetitions, mode.trials.size());
  std::vector<double> errors, table1;
  for (std::size_t i = 0; i < n; ++i) {
    const ReportTrial& t = mode.trials[i];
    if (t.path_error_mm) errors.push_back(*t.path_error_mm);
    if (t.table1_error_mm) table1.push_back(*t.table1_error_mm);
    md_row(md,
           {std::to_string(i + 1), xyz(t.ideal_W_mm), xyz(t.reached_W_mm), fixed(t.path_error_mm),
            xyz(t.table1_ideal_R_mm), xyz(t.table1_reached_R_mm), fixed(t.table1_error_mm)});
  }
  md_row(md, {"mean", "", "", fixed(mean_if_any(errors)), "", "", fixed(mean_if_any(table1))});
}

void trial_table(std::ostringstream& md, const ReportMode& mode) {
  md_header(md,
            {"trial", "outcome", "reason", "task time (s)", "grasp error (mm)", "path error (mm)"},
            3);
  for (const ReportTrial& t : mode.trials) {
    md_row(md, {integer(t.trial), md_text(t.outcome), md_text(t.reason), fixed(t.task_time_s),
                fixed(t.grasp_error_mm), fixed(t.path_error_mm)});
  }
}

// The fault campaign (`--faults`): one row per kind, then each kind's non-grasped trials.

void fault_table(std::ostringstream& md, const std::vector<ReportFault>& faults) {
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
  for (const ReportFault& f : faults) {
    std::string reasons;
    for (const auto& [reason, count] : f.reasons) {
      if (!reasons.empty()) reasons += ", ";
      reasons += reason + " " + count;
    }
    md << "| " << md_cell(f.name) << " | " << md_cell(f.required) << " | " << integer(f.trials)
       << " | " << integer(f.grasped) << " | " << integer(f.suture_ready) << " | "
       << integer(f.held_safely) << " | " << integer(f.unsafe_events) << " | " << integer(f.met)
       << " | " << fixed(f.task_time_mean_s) << " | " << md_cell(reasons) << " |\n";
  }
}

void fault_trials(std::ostringstream& md, const ReportFault& f) {
  bool header = false;
  for (const ReportFaultTrial& t : f.trial_results) {
    if (t.outcome == "suture_ready" || t.outcome == "grasped") continue;
    if (!header) {
      md << "\n### " << md_text(f.name) << ": trials not grasped\n\n"
         << "| trial | outcome | reason | final state | held safely | schedule |\n"
            "|---:|---|---|---|---|---|\n";
      header = true;
    }
    md << "| " << integer(t.trial) << " | " << md_cell(t.outcome) << " | " << md_cell(t.reason)
       << " | " << md_cell(t.final_state) << " | " << (t.held_safely ? "yes" : "no") << " | "
       << md_cell(t.fault_schedule) << " |\n";
  }
}

}  // namespace

namespace report {

std::string markdown(const ReportResults& results) {
  const std::vector<ReportMode>& modes = results.modes;
  std::ostringstream md;
  md << "# Autonomous needle pick-up: evaluation report\n\n";
  md << "Autonomous pick-up of a suturing needle with the simulated dVRK, reproducing the protocol "
        "of D'Ettorre et al., ICRA 2018 (32 of 40 grasps, 3.2 mm mean path error, 8 s task). "
     << integer(modes[0].figures.trials) << " trials were run from seed "
     << results.seed.value_or(std::string(kNoData))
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
  summary_table(md, modes, results.paper);

  md << "\n## Approach error per axis\n\n"
        "Signed approach error in W per axis, over the trials' samples (mm).\n\n";
  approach_table(md, modes);
  md << "\n![approach error](approach_error.svg)\n";

  md << "\n## Path-planning repetitions (Table I format)\n";
  for (const ReportMode& m : modes) {
    md << "\n### " << m.name << "\n\n";
    table_one(md, m);
  }

  md << "\n## Per-trial results\n";
  for (const ReportMode& m : modes) {
    md << "\n### " << m.name << "\n\n";
    trial_table(md, m);
  }
  md << "\n![grasp error](grasp_error.svg)\n";
  if (results.faults) {
    fault_table(md, *results.faults);
    for (const ReportFault& f : *results.faults) fault_trials(md, f);
  }
  return md.str();
}

}  // namespace report

std::string report_markdown(const nlohmann::json& results) {
  return report::markdown(report::parse_report_results(results));
}

}  // namespace needlepick::evaluation
