#include <algorithm>
#include <cmath>
#include <cstdio>
#include <initializer_list>
#include <stdexcept>
#include <utility>

#include "core/statistics.h"
#include "evaluation/report_parts.h"

namespace needlepick::evaluation::report {
namespace {

// Reading: a statistic is missing when any level of its path is missing, null or not a finite
// number; only the fields the report cannot do without are required.

std::optional<double> as_number(const json& value) {
  if (!value.is_number()) return std::nullopt;
  const double v = value.get<double>();
  return std::isfinite(v) ? std::optional<double>(v) : std::nullopt;
}

/// value[key]..., or nullopt when any level is missing, null or not a finite number.
std::optional<double> number_at(const json& value, std::initializer_list<const char*> path) {
  const json* node = &value;
  for (const char* key : path) {
    if (!node->is_object() || !node->contains(key)) return std::nullopt;
    node = &(*node)[key];
  }
  return as_number(*node);
}

/// value[key] when it is a string, else "".
std::string string_at(const json& value, const char* key) {
  if (!value.is_object() || !value.contains(key) || !value[key].is_string()) return "";
  return value[key].get<std::string>();
}

/// The 3-vector value[key], each element missing unless a finite number.
OptionalXyz xyz_at(const json& value, const char* key) {
  OptionalXyz v;
  if (!value.is_object() || !value.contains(key) || !value[key].is_array()) return v;
  const json& a = value[key];
  for (std::size_t i = 0; i < v.size() && i < a.size(); ++i) v[i] = as_number(a[i]);
  return v;
}

void require(const json& results, const char* field, const char* type_name, bool type_ok,
             const std::string& prefix) {
  if (!results.contains(field) || results[field].is_null()) {
    throw std::invalid_argument("evaluation report: results lack the field \"" + prefix + field +
                                "\"");
  }
  if (!type_ok) {
    throw std::invalid_argument("evaluation report: results field \"" + prefix + field +
                                "\" must be " + type_name);
  }
}

void validate(const json& results, const std::string& prefix) {
  if (!results.is_object()) {
    throw std::invalid_argument("evaluation report: results" +
                                (prefix.empty()
                                     ? std::string()
                                     : " field \"" + prefix.substr(0, prefix.size() - 1) + "\"") +
                                " must be an object");
  }
  require(results, "trials", "a number",
          results.contains("trials") && results["trials"].is_number(), prefix);
  require(results, "trial_results", "an array",
          results.contains("trial_results") && results["trial_results"].is_array(), prefix);
  require(results, "approach_error_mm", "an object",
          results.contains("approach_error_mm") && results["approach_error_mm"].is_object(),
          prefix);
}

ReportFigures figures_of(const json& r) {
  ReportFigures f;
  f.trials = number_at(r, {"trials"});
  f.grasped = number_at(r, {"grasped"});
  f.suture_ready = number_at(r, {"suture_ready"});
  f.missed_near = number_at(r, {"missed_near"});
  f.missed_far = number_at(r, {"missed_far"});
  f.missed_beyond_20mm = number_at(r, {"missed_beyond_20mm"});
  f.aborted = number_at(r, {"aborted"});
  f.grasp_error_mean_mm = number_at(r, {"grasp_error_mm", "mean"});
  f.path_error_mean_mm = number_at(r, {"path_error_mm", "mean"});
  f.table1_error_mean_mm = number_at(r, {"table1_error_mm", "mean"});
  f.task_time_mean_s = number_at(r, {"task_time_s", "mean"});
  f.unsafe_events = number_at(r, {"unsafe_events"});
  f.wall_time_s = number_at(r, {"wall_time_s"});
  return f;
}

/// The paper's figures (D'Ettorre et al. ICRA 2018), unless the results carry a "paper" object.
ReportFigures paper_of(const json& results) {
  if (results.contains("paper") && results["paper"].is_object()) {
    return figures_of(results["paper"]);
  }
  ReportFigures f;
  f.trials = 40;
  f.grasped = 32;
  f.missed_near = 3;
  f.missed_far = 5;
  f.missed_beyond_20mm = 5;
  f.path_error_mean_mm = 3.2;
  f.task_time_mean_s = 8.0;
  return f;
}

ReportTrial trial_of(const json& t) {
  ReportTrial trial;
  trial.trial = number_at(t, {"trial"});
  trial.outcome = string_at(t, "outcome");
  trial.reason = string_at(t, "reason");
  trial.task_time_s = number_at(t, {"task_time_s"});
  trial.grasp_error_mm = number_at(t, {"grasp_error_mm"});
  trial.path_error_mm = number_at(t, {"path_error_mm"});
  trial.table1_error_mm = number_at(t, {"table1_error_mm"});
  trial.approach_error_mm = xyz_at(t, "approach_error_mm");
  trial.ideal_W_mm = xyz_at(t, "ideal_W_mm");
  trial.reached_W_mm = xyz_at(t, "reached_W_mm");
  trial.table1_ideal_R_mm = xyz_at(t, "table1_ideal_R_mm");
  trial.table1_reached_R_mm = xyz_at(t, "table1_reached_R_mm");
  return trial;
}

std::optional<BoxStats> box_of_samples(std::vector<double> v) {
  const std::optional<BoxSummary> box = box_summary(std::move(v));
  if (!box) return std::nullopt;
  return BoxStats{box->min, box->p25, box->median, box->p75, box->max, box->mean, box->count};
}

std::optional<BoxStats> box_of_aggregate(const json& aggregate, const char* axis) {
  if (!aggregate.contains(axis)) return std::nullopt;
  const json& a = aggregate[axis];
  const auto min = number_at(a, {"min"}), p25 = number_at(a, {"p25"});
  const auto median = number_at(a, {"median"}), p75 = number_at(a, {"p75"});
  const auto max = number_at(a, {"max"});
  if (!min || !p25 || !median || !p75 || !max) return std::nullopt;
  return BoxStats{*min, *p25, *median, *p75, *max, number_at(a, {"mean"}), 0};
}

/// A mode from its results object, validated (`prefix` names it in errors: "tool_loop_off.").
ReportMode mode_of(const json& r, const std::string& prefix, std::string name, std::string loop,
                   std::string colour, bool ours) {
  validate(r, prefix);
  ReportMode mode;
  mode.name = std::move(name);
  mode.loop = std::move(loop);
  mode.colour = std::move(colour);
  mode.ours = ours;
  mode.figures = figures_of(r);
  for (const json& t : r["trial_results"]) mode.trials.push_back(trial_of(t));
  const json& aggregate = r["approach_error_mm"];
  for (std::size_t axis = 0; axis < kAxes.size(); ++axis) {
    auto& samples = mode.approach_samples_mm[axis];
    for (const ReportTrial& t : mode.trials) {
      if (t.approach_error_mm[axis]) samples.push_back(*t.approach_error_mm[axis]);
    }
    mode.approach_box_mm[axis] = box_of_samples(samples);
    if (!mode.approach_box_mm[axis]) {
      mode.approach_box_mm[axis] = box_of_aggregate(aggregate, kAxes[axis]);
    }
  }
  mode.approach_norm_mm = {number_at(aggregate, {"norm", "mean"}),
                           number_at(aggregate, {"norm", "median"}),
                           number_at(aggregate, {"norm", "max"})};
  return mode;
}

std::vector<ReportMode> modes_of(const json& results) {
  const bool loop_on =
      !(results.is_object() && results.contains("tool_loop") && results["tool_loop"] == false);
  std::vector<ReportMode> modes;
  modes.push_back(mode_of(results, "", loop_on ? "tool loop on" : "tool loop off",
                          loop_on ? "on" : "off", "#1f77b4", true));
  if (results.contains("tool_loop_off") && !results["tool_loop_off"].is_null()) {
    modes.push_back(mode_of(results["tool_loop_off"], "tool_loop_off.", "tool loop off", "off",
                            "#ff7f0e", true));
  }
  if (results.contains("methods") && results["methods"].is_object()) {
    const char* colours[] = {"#2ca02c", "#d62728", "#9467bd"};
    std::size_t k = 0;
    for (const auto& [name, m] : results["methods"].items()) {
      if (name == "needlepick") continue;
      const std::string label = name == "paper" ? "paper's method, simulated" : name + " method";
      modes.push_back(mode_of(m, "methods." + name + ".", label, name, colours[k++ % 3], false));
    }
  }
  return modes;
}

/// Throws unless t[key] is absent or passes `is` ("a string": `type_name`).
void require_type_if_present(const json& t, const char* key, bool (json::*is)() const noexcept,
                             const char* type_name, const std::string& field) {
  if (t.contains(key) && !(t[key].*is)()) {
    throw std::invalid_argument("evaluation report: results field \"" + field + "." + key +
                                "\" must be " + type_name);
  }
}

/// A fault trial; `field` names it in errors ("faults.KIND.trial_results[2]").
ReportFaultTrial fault_trial_of(const json& t, const std::string& field) {
  if (!t.is_object()) {
    throw std::invalid_argument("evaluation report: results field \"" + field +
                                "\" must be an object");
  }
  require_type_if_present(t, "outcome", &json::is_string, "a string", field);
  require_type_if_present(t, "held_safely", &json::is_boolean, "a boolean", field);
  ReportFaultTrial trial;
  trial.trial = number_at(t, {"trial"});
  trial.outcome = string_at(t, "outcome");
  trial.reason = string_at(t, "reason");
  trial.final_state = string_at(t, "final_state");
  trial.fault_schedule = string_at(t, "fault_schedule");
  trial.held_safely = t.contains("held_safely") && t["held_safely"].get<bool>();
  return trial;
}

ReportFault fault_of(const std::string& name, const json& f) {
  ReportFault fault;
  fault.name = name;
  fault.required = string_at(f, "required");
  fault.trials = number_at(f, {"trials"});
  fault.grasped = number_at(f, {"grasped"});
  fault.suture_ready = number_at(f, {"suture_ready"});
  fault.held_safely = number_at(f, {"held_safely"});
  fault.unsafe_events = number_at(f, {"unsafe_events"});
  fault.met = number_at(f, {"met"});
  fault.task_time_mean_s = number_at(f, {"task_time_s", "mean"});
  if (f.contains("reasons") && f["reasons"].is_object()) {
    for (const auto& [reason, count] : f["reasons"].items()) {
      fault.reasons.emplace_back(reason, count.dump());
    }
  }
  if (f.contains("trial_results") && f["trial_results"].is_array()) {
    const json& trials = f["trial_results"];
    for (std::size_t i = 0; i < trials.size(); ++i) {
      fault.trial_results.push_back(fault_trial_of(
          trials[i], "faults." + name + ".trial_results[" + std::to_string(i) + "]"));
    }
  }
  return fault;
}

}  // namespace

ReportResults parse_report_results(const json& results) {
  ReportResults parsed;
  parsed.modes = modes_of(results);
  parsed.paper = paper_of(results);
  if (results.contains("seed") && results["seed"].is_number()) {
    parsed.seed = results["seed"].dump();
  }
  if (results.contains("faults") && results["faults"].is_object()) {
    parsed.faults.emplace();
    for (const auto& [name, f] : results["faults"].items()) {
      parsed.faults->push_back(fault_of(name, f));
    }
  }
  return parsed;
}

std::optional<double> mean_if_any(const std::vector<double>& v) {
  if (v.empty()) return std::nullopt;
  return mean_of(v);
}

std::string fixed(std::optional<double> v, int decimals) {
  if (!v) return std::string(kNoData);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, *v);
  std::string s = buf;
  // A tiny negative value rounds to "-0.00": print it as "0.00".
  if (s[0] == '-' && s.find_first_not_of("0.", 1) == std::string::npos) s.erase(0, 1);
  return s;
}

std::string integer(std::optional<double> v) {
  if (!v) return std::string(kNoData);
  return std::to_string(std::llround(*v));
}

std::string count_of(std::optional<double> n, std::optional<double> total) {
  if (!n) return std::string(kNoData);
  if (!total || *total <= 0.0) return integer(n);
  return integer(n) + "/" + integer(total) + " (" + fixed(100.0 * *n / *total, 1) + " %)";
}

std::string xyz(const OptionalXyz& v) {
  return fixed(v[0]) + ", " + fixed(v[1]) + ", " + fixed(v[2]);
}

std::string xml_escape(std::string_view text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&apos;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

}  // namespace needlepick::evaluation::report
