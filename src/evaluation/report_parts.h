// The parts of the evaluation report (report.h) that its Markdown (report_markdown.cc) and its
// plots (report_svg.cc) share: reading the results object that `needlepick evaluate` prints
// (every statistic optional: the evaluator writes NaN as null), the box statistics of the
// approach error, and number formatting. Internal to evaluation/.
#pragma once

#include <array>
#include <cstddef>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace needlepick::evaluation::report {

using nlohmann::json;

/// Printed for a statistic without samples (JSON null), so that "no data" never reads as 0.
inline constexpr std::string_view kNoData = "\u2013";
inline constexpr std::size_t kTableOneRepetitions = 15;  // the paper's Table I lists 15 repetitions
inline constexpr std::array<const char*, 3> kAxes = {"x", "y", "z"};

/// One column of the report: the results with the tool loop on (top level) or off.
struct Mode {
  const json* results;
  std::string name;    // "tool loop on" / "tool loop off" / "paper's method, simulated"
  std::string loop;    // "on" / "off" / the method's name
  std::string colour;  // plot colour
  bool ours = true;    // our method (top level or its tool-loop-off comparison)
};

/// The modes present in `results`, validated: ours as task.json has it (the tool loop on
/// unless "tool_loop" says false), then off when "tool_loop_off" is there, then the other
/// methods of "methods" (`evaluate --methods`). Throws std::invalid_argument naming a missing
/// or mistyped field.
std::vector<Mode> modes_of(const json& results);

/// results[key]..., or nullopt when any level is missing, null or not a finite number.
std::optional<double> number_at(const json& results, std::initializer_list<const char*> path);
/// Element `i` of the array `value[key]` (a 3-vector in mm), or nullopt.
std::optional<double> element_at(const json& value, const char* key, std::size_t i);
/// value[key] when it is a string, else "".
std::string string_at(const json& value, const char* key);
/// The mode's "trial_results" array.
const json& trials_of(const Mode& mode);

/// The mean, or nothing without samples (printed as no data rather than "nan").
std::optional<double> mean_if_any(const std::vector<double>& v);

/// The five numbers of a box plot, plus the mean and sample count (0 when taken from the
/// evaluator's aggregates because trial_results carried no samples).
struct BoxStats {
  double min = 0.0, p25 = 0.0, median = 0.0, p75 = 0.0, max = 0.0;
  std::optional<double> mean;
  std::size_t count = 0;
};
/// Per-trial signed approach error on W axis `axis` (0, 1, 2). Unit: mm.
std::vector<double> approach_samples(const Mode& mode, std::size_t axis);
/// The box of the signed approach error on W axis `axis` (0, 1, 2; mm) from the per-trial
/// samples, or from the aggregates when there are none.
std::optional<BoxStats> approach_box(const Mode& mode, std::size_t axis);

// Text formatting. Lengths in mm and times in s all get 2 decimals (10 µm resolution is well
// below the 1 mm goal), percentages 1.

/// `decimals` decimals ("-0.00" printed as "0.00"); kNoData for nothing.
std::string fixed(std::optional<double> v, int decimals = 2);
/// Rounded to an integer; kNoData for nothing.
std::string integer(std::optional<double> v);
/// "4/5 (80.0 %)", or just "4" when the total is unknown.
std::string count_of(std::optional<double> n, std::optional<double> total);
/// The 3-vector trial[key] as "x, y, z".
std::string xyz(const json& trial, const char* key);
/// Text for XML content and attribute values.
std::string xml_escape(std::string_view text);

/// approach_error.svg: the signed approach error per W axis, a box per mode.
std::string box_plot(const std::vector<Mode>& modes);
/// grasp_error.svg: the grasp error per trial and mode, misses in a band above, the 1 mm goal.
std::string grasp_plot(const std::vector<Mode>& modes);

}  // namespace needlepick::evaluation::report
