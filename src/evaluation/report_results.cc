#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <utility>

#include "core/statistics.h"
#include "evaluation/report_parts.h"

namespace needlepick::evaluation::report {
namespace {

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
                                (prefix.empty() ? std::string() : " field \"" + prefix + "\"") +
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

std::optional<double> as_number(const json& value) {
  if (!value.is_number()) return std::nullopt;
  const double v = value.get<double>();
  return std::isfinite(v) ? std::optional<double>(v) : std::nullopt;
}

std::optional<BoxStats> box_of_samples(std::vector<double> v) {
  const std::optional<BoxSummary> box = box_summary(std::move(v));
  if (!box) return std::nullopt;
  return BoxStats{box->min, box->p25, box->median, box->p75, box->max, box->mean, box->count};
}

std::optional<BoxStats> box_of_aggregate(const json& axis) {
  const auto min = number_at(axis, {"min"}), p25 = number_at(axis, {"p25"});
  const auto median = number_at(axis, {"median"}), p75 = number_at(axis, {"p75"});
  const auto max = number_at(axis, {"max"});
  if (!min || !p25 || !median || !p75 || !max) return std::nullopt;
  return BoxStats{*min, *p25, *median, *p75, *max, number_at(axis, {"mean"}), 0};
}

}  // namespace

std::vector<Mode> modes_of(const json& results) {
  validate(results, "");
  const bool loop_on = !(results.contains("tool_loop") && results["tool_loop"] == false);
  std::vector<Mode> modes{{&results, loop_on ? "tool loop on" : "tool loop off",
                           loop_on ? "on" : "off", "#1f77b4", true}};
  if (results.contains("tool_loop_off") && !results["tool_loop_off"].is_null()) {
    validate(results["tool_loop_off"], "tool_loop_off.");
    modes.push_back({&results["tool_loop_off"], "tool loop off", "off", "#ff7f0e", true});
  }
  if (results.contains("methods") && results["methods"].is_object()) {
    const char* colours[] = {"#2ca02c", "#d62728", "#9467bd"};
    std::size_t k = 0;
    for (const auto& [name, m] : results["methods"].items()) {
      if (name == "needlepick") continue;
      validate(m, "methods." + name + ".");
      const std::string label = name == "paper" ? "paper's method, simulated" : name + " method";
      modes.push_back({&m, label, name, colours[k++ % 3], false});
    }
  }
  return modes;
}

std::optional<double> number_at(const json& results, std::initializer_list<const char*> path) {
  const json* node = &results;
  for (const char* key : path) {
    if (!node->is_object() || !node->contains(key)) return std::nullopt;
    node = &(*node)[key];
  }
  return as_number(*node);
}

std::optional<double> element_at(const json& value, const char* key, std::size_t i) {
  if (!value.is_object() || !value.contains(key)) return std::nullopt;
  const json& a = value[key];
  if (!a.is_array() || i >= a.size()) return std::nullopt;
  return as_number(a[i]);
}

std::string string_at(const json& value, const char* key) {
  if (!value.is_object() || !value.contains(key) || !value[key].is_string()) return "";
  return value[key].get<std::string>();
}

const json& trials_of(const Mode& mode) { return (*mode.results)["trial_results"]; }

std::optional<double> mean_if_any(const std::vector<double>& v) {
  if (v.empty()) return std::nullopt;
  return mean_of(v);
}

std::vector<double> approach_samples(const Mode& mode, std::size_t axis) {
  std::vector<double> samples;
  for (const json& trial : trials_of(mode)) {
    if (const auto e = element_at(trial, "approach_error_mm", axis)) samples.push_back(*e);
  }
  return samples;
}

std::optional<BoxStats> approach_box(const Mode& mode, std::size_t axis) {
  if (auto box = box_of_samples(approach_samples(mode, axis))) return box;
  const json& aggregate = (*mode.results)["approach_error_mm"];
  if (!aggregate.contains(kAxes[axis])) return std::nullopt;
  return box_of_aggregate(aggregate[kAxes[axis]]);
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

std::string xyz(const json& trial, const char* key) {
  return fixed(element_at(trial, key, 0)) + ", " + fixed(element_at(trial, key, 1)) + ", " +
         fixed(element_at(trial, key, 2));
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
