// The parts of the evaluation report (report.h) that its Markdown (report_markdown.cc) and its
// plots (report_svg.cc) share: the typed summary of the results object that `needlepick evaluate`
// prints, read and validated in one place (report_results.cc; every statistic optional: the
// evaluator writes NaN as null), and number formatting. Internal to evaluation/.
#pragma once

#include <array>
#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace needlepick::evaluation::report {

using nlohmann::json;

/// Printed for a statistic without samples (JSON null), so that "no data" never reads as 0.
inline constexpr std::string_view kNoData = "\u2013";
inline constexpr std::size_t kTableOneRepetitions = 15;  // the paper's Table I lists 15 repetitions
inline constexpr std::array<const char*, 3> kAxes = {"x", "y", "z"};

/// A 3-vector of the results (x, y, z), each element missing when null or absent. Unit: mm.
using OptionalXyz = std::array<std::optional<double>, 3>;

/// One entry of a mode's "trial_results". Every field is missing (or "") when the trial lacks it.
struct ReportTrial {
  std::optional<double> trial;  // the trial's index
  std::string outcome;          // "suture_ready", "grasped", "missed_near", ...
  std::string reason;
  std::optional<double> task_time_s, grasp_error_mm, path_error_mm, table1_error_mm;
  OptionalXyz approach_error_mm;  // signed, in W
  OptionalXyz ideal_W_mm, reached_W_mm;
  OptionalXyz table1_ideal_R_mm, table1_reached_R_mm;  // the paper's Table I quantity, in R
};

/// The figures of one column of the summary table: a mode's, or the paper's.
struct ReportFigures {
  std::optional<double> trials, grasped, suture_ready, missed_near, missed_far, missed_beyond_20mm,
      aborted;
  std::optional<double> grasp_error_mean_mm, path_error_mean_mm, table1_error_mean_mm;
  std::optional<double> task_time_mean_s;
  std::optional<double> unsafe_events, wall_time_s;
};

/// The five numbers of a box plot, plus the mean and sample count (0 when taken from the
/// evaluator's aggregates because trial_results carried no samples).
struct BoxStats {
  double min = 0.0, p25 = 0.0, median = 0.0, p75 = 0.0, max = 0.0;
  std::optional<double> mean;
  std::size_t count = 0;
};

/// The norm of the approach error over the trials ("approach_error_mm"."norm"). Unit: mm.
struct NormStats {
  std::optional<double> mean, median, max;
};

/// One column of the report: the results with the tool loop on (top level) or off, or a method.
struct ReportMode {
  std::string name;    // "tool loop on" / "tool loop off" / "paper's method, simulated"
  std::string loop;    // "on" / "off" / the method's name
  std::string colour;  // plot colour
  bool ours = true;    // our method (top level or its tool-loop-off comparison)
  ReportFigures figures;
  std::vector<ReportTrial> trials;
  /// Per W axis (x, y, z): the trials' signed approach errors, and their box (from the samples,
  /// or from the aggregates when there are none; missing when neither has it). Unit: mm.
  std::array<std::vector<double>, 3> approach_samples_mm;
  std::array<std::optional<BoxStats>, 3> approach_box_mm;
  NormStats approach_norm_mm;
};

/// A fault campaign trial ("faults".KIND."trial_results").
struct ReportFaultTrial {
  std::optional<double> trial;
  std::string outcome, reason, final_state, fault_schedule;
  bool held_safely = false;
};

/// One fault kind of the campaign (`evaluate --faults`).
struct ReportFault {
  std::string name, required;
  std::optional<double> trials, grasped, suture_ready, held_safely, unsafe_events, met;
  std::optional<double> task_time_mean_s;
  std::vector<std::pair<std::string, std::string>> reasons;  // reason, its count as printed
  std::vector<ReportFaultTrial> trial_results;
};

/// The typed summary of a results object.
struct ReportResults {
  /// Ours as task.json has it (the tool loop on unless "tool_loop" says false), then off when
  /// "tool_loop_off" is there, then the other methods of "methods" (`evaluate --methods`).
  std::vector<ReportMode> modes;
  ReportFigures paper;              // the results' "paper" object, or the paper's own figures
  std::optional<std::string> seed;  // as the JSON number prints (a u64 stays exact)
  std::optional<std::vector<ReportFault>> faults;  // when the results have "faults"
};

/// Reads and validates `results`. Throws std::invalid_argument naming a missing or mistyped
/// field ("tool_loop_off.trial_results", "faults.KIND.trial_results[2].outcome", ...).
ReportResults parse_report_results(const json& results);

/// The mean, or nothing without samples (printed as no data rather than "nan").
std::optional<double> mean_if_any(const std::vector<double>& v);

// Text formatting. Lengths in mm and times in s all get 2 decimals (10 µm resolution is well
// below the 1 mm goal), percentages 1.

/// `decimals` decimals ("-0.00" printed as "0.00"); kNoData for nothing.
std::string fixed(std::optional<double> v, int decimals = 2);
/// Rounded to an integer; kNoData for nothing.
std::string integer(std::optional<double> v);
/// "4/5 (80.0 %)", or just "4" when the total is unknown.
std::string count_of(std::optional<double> n, std::optional<double> total);
/// The 3-vector as "x, y, z".
std::string xyz(const OptionalXyz& v);
/// Text for XML content and attribute values.
std::string xml_escape(std::string_view text);

/// report.md.
std::string markdown(const ReportResults& results);
/// approach_error.svg: the signed approach error per W axis, a box per mode.
std::string box_plot(const std::vector<ReportMode>& modes);
/// grasp_error.svg: the grasp error per trial and mode, misses in a band above, the 1 mm goal.
std::string grasp_plot(const std::vector<ReportMode>& modes);

}  // namespace needlepick::evaluation::report
