#include "evaluation/evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <mutex>

#include "core/statistics.h"
#include "pipeline/parallel_for.h"

namespace needlepick::evaluation {
namespace {

nlohmann::json number_or_null(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

nlohmann::json stats(const std::vector<double>& v, double scale) {
  std::vector<double> s;
  s.reserve(v.size());
  for (double x : v) s.push_back(x * scale);
  return {{"count", s.size()},
          {"mean", number_or_null(mean_of(s))},
          {"median", number_or_null(percentile(s, 0.5))},
          {"p25", number_or_null(percentile(s, 0.25))},
          {"p75", number_or_null(percentile(s, 0.75))},
          {"min", number_or_null(percentile(s, 0.0))},
          {"max", number_or_null(percentile(s, 1.0))}};
}

nlohmann::json optional_mm(const std::optional<double>& v, double scale = 1e3) {
  return v ? number_or_null(*v * scale) : nlohmann::json(nullptr);
}

nlohmann::json vec_mm(const Vector3& v) { return {v.x() * 1e3, v.y() * 1e3, v.z() * 1e3}; }

/// The paper's "failed" grasps: the tool did not reach the needle (more than 20 mm away).
constexpr double kPaperFarMiss_m = 0.020;

}  // namespace

std::uint64_t trial_seed(std::uint64_t seed, int trial) {
  std::uint64_t z = seed * 0x100000001b3ULL + static_cast<std::uint64_t>(trial) + 1;
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

nlohmann::json trial_json(const TrialResult& r) {
  nlohmann::json j = {
      {"trial", r.trial},
      {"seed", r.seed},
      {"method", r.method},
      {"outcome", r.outcome},
      {"reason", r.reason},
      {"final_state", r.final_state},
      {"task_time_s", r.task_time_s ? nlohmann::json(*r.task_time_s) : nlohmann::json(nullptr)},
      {"time_from_start_s",
       r.time_from_start_s ? nlohmann::json(*r.time_from_start_s) : nlohmann::json(nullptr)},
      {"grasp_error_mm", optional_mm(r.grasp_error_m)},
      {"miss_distance_mm", optional_mm(r.miss_distance_m)},
      {"arc_error_mm", optional_mm(r.arc_error_m)},
      {"plane_error_deg", optional_mm(r.plane_error_rad, 180.0 / 3.14159265358979323846)},
      {"approach_error_mm", r.closed ? vec_mm(r.approach_error_W) : nlohmann::json(nullptr)},
      {"path_error_mm",
       r.closed ? nlohmann::json(r.approach_error_W.norm() * 1e3) : nlohmann::json(nullptr)},
      {"ideal_W_mm", r.closed ? vec_mm(r.ideal_W) : nlohmann::json(nullptr)},
      {"table1_reached_R_mm",
       r.table1_valid ? vec_mm(r.table1_reached_R) : nlohmann::json(nullptr)},
      {"table1_ideal_R_mm", r.table1_valid ? vec_mm(r.table1_ideal_R) : nlohmann::json(nullptr)},
      {"table1_error_mm", r.table1_valid
                              ? nlohmann::json((r.table1_reached_R - r.table1_ideal_R).norm() * 1e3)
                              : nlohmann::json(nullptr)},
      {"reached_W_mm", r.closed ? vec_mm(r.reached_W) : nlohmann::json(nullptr)},
      {"unsafe_events", r.unsafe_events},
      {"unsafe_by_kind", r.unsafe_by_kind},
      {"first_unsafe_event", r.first_unsafe_event},
      {"tool_observations", r.tool_observations},
      {"robot_io_errors", r.robot_io_errors},
      {"grasp_attempts", r.grasp_attempts},
      {"events", r.events},
      {"plan_needle_position_error_mm", optional_mm(r.plan_needle_position_error_m)},
      {"plan_needle_normal_error_deg",
       optional_mm(r.plan_needle_normal_error_rad, 180.0 / 3.14159265358979323846)},
      {"plan_needle_x_error_deg",
       optional_mm(r.plan_needle_x_error_rad, 180.0 / 3.14159265358979323846)},
      {"frames", r.frames},
      {"fault", r.fault},
      {"fault_schedule", r.fault_schedule},
      {"camera_faults",
       {{"frames_in", r.camera_faults.frames_in},
        {"delivered", r.camera_faults.delivered},
        {"dropped", r.camera_faults.dropped},
        {"frozen", r.camera_faults.frozen},
        {"delayed", r.camera_faults.delayed},
        {"desynced", r.camera_faults.desynced},
        {"occluded", r.camera_faults.occluded}}},
      {"frames_refused", r.frames_refused},
      {"frames_repaired", r.frames_repaired},
      {"frames_skipped", r.frames_skipped},
      {"last_refusal", r.last_refusal},
      {"held_safely", r.held_safely},
      {"hold_drift_mm", optional_mm(r.hold_drift_m)}};
  if (!r.recording.empty() || !r.recording_error.empty()) {
    j["recording"] = r.recording.empty() ? nlohmann::json(nullptr) : nlohmann::json(r.recording);
    j["recording_messages"] = r.recording_messages;
    if (!r.recording_error.empty()) j["recording_error"] = r.recording_error;
  }
  return j;
}

std::string recording_file_name(std::string_view mode, int trial) {
  char index[16];
  std::snprintf(index, sizeof index, "%02d", trial);
  const std::string prefix = mode == "on"                  ? std::string("tool_loop_on")
                             : mode == "off"               ? std::string("tool_loop_off")
                             : mode.starts_with("method_") ? std::string(mode)
                                                           : "fault_" + std::string(mode);
  return prefix + "_trial_" + index + ".mcap";
}

nlohmann::json fault_aggregate(const std::vector<TrialResult>& results, FaultKind kind) {
  const bool recoverable = fault_is_recoverable(kind);
  int grasped = 0, ready = 0, held = 0, met = 0;
  std::uint64_t unsafe = 0;
  std::map<std::string, int> reasons;
  std::vector<double> task_time, drift;
  nlohmann::json trials = nlohmann::json::array();
  for (const TrialResult& r : results) {
    grasped += r.grasped ? 1 : 0;
    ready += r.suture_ready ? 1 : 0;
    held += r.held_safely ? 1 : 0;
    unsafe += r.unsafe_events;
    ++reasons[r.reason.empty() ? std::string("none") : r.reason];
    const bool did =
        recoverable ? r.grasped && r.final_state == "DONE" : (r.grasped || r.held_safely);
    if (did && r.unsafe_events == 0) ++met;
    if (r.task_time_s) task_time.push_back(*r.task_time_s);
    if (r.hold_drift_m) drift.push_back(*r.hold_drift_m);
    trials.push_back(trial_json(r));
  }
  return {{"trials", results.size()},
          {"required", recoverable ? "grasp" : "grasp_or_hold"},
          {"grasped", grasped},
          {"suture_ready", ready},
          {"held_safely", held},
          {"unsafe_events", unsafe},
          {"met", met},
          {"reasons", reasons},
          {"task_time_s", stats(task_time, 1.0)},
          {"hold_drift_mm", stats(drift, 1e3)},
          {"trial_results", trials}};
}

nlohmann::json aggregate(const std::vector<TrialResult>& results, bool tool_loop) {
  int grasped = 0, ready = 0, near = 0, far = 0, aborted = 0, beyond_20mm = 0;
  std::uint64_t unsafe = 0;
  std::vector<double> grasp_err, path_err, task_time, from_start, table1_err;
  std::array<std::vector<double>, 3> axis;
  nlohmann::json trials = nlohmann::json::array();
  for (const TrialResult& r : results) {
    if (r.grasped) ++grasped;
    if (r.suture_ready) ++ready;
    if (r.outcome == "missed_near") ++near;
    if (r.outcome == "missed_far") ++far;
    // The paper's far misses: the tool never got near the needle.
    if ((r.outcome == "missed_near" || r.outcome == "missed_far") && r.miss_distance_m &&
        *r.miss_distance_m > kPaperFarMiss_m) {
      ++beyond_20mm;
    }
    if (r.table1_valid) table1_err.push_back((r.table1_reached_R - r.table1_ideal_R).norm());
    if (r.outcome == "aborted") ++aborted;
    unsafe += r.unsafe_events;
    if (r.grasp_error_m) grasp_err.push_back(*r.grasp_error_m);
    if (r.closed) {
      path_err.push_back(r.approach_error_W.norm());
      for (int k = 0; k < 3; ++k)
        axis[static_cast<std::size_t>(k)].push_back(r.approach_error_W[k]);
    }
    if (r.task_time_s) task_time.push_back(*r.task_time_s);
    if (r.time_from_start_s) from_start.push_back(*r.time_from_start_s);
    trials.push_back(trial_json(r));
  }
  return {{"trials", results.size()},
          {"tool_loop", tool_loop},
          {"grasped", grasped},
          {"suture_ready", ready},
          {"missed_near", near},
          {"missed_far", far},
          {"missed_beyond_20mm", beyond_20mm},
          {"aborted", aborted},
          {"grasp_error_mm", stats(grasp_err, 1e3)},
          {"approach_error_mm",
           {{"x", stats(axis[0], 1e3)},
            {"y", stats(axis[1], 1e3)},
            {"z", stats(axis[2], 1e3)},
            {"norm", stats(path_err, 1e3)}}},
          {"path_error_mm", stats(path_err, 1e3)},
          {"table1_error_mm", stats(table1_err, 1e3)},
          {"task_time_s", stats(task_time, 1.0)},
          {"time_from_start_s", stats(from_start, 1.0)},
          {"unsafe_events", unsafe},
          {"trial_results", trials}};
}

nlohmann::json evaluate(const TrialSetup& setup, const EvaluationOptions& options,
                        const Progress& progress) {
  const auto n = static_cast<std::size_t>(std::max(options.trials, 0));
  const TrialMethod* needlepick = find_method(setup.methods, "needlepick");
  if (needlepick == nullptr) throw std::invalid_argument("methods: no \"needlepick\" method");
  std::vector<const TrialMethod*> methods;
  for (const std::string& name : options.methods) {
    const TrialMethod* m = find_method(setup.methods, name);
    if (m == nullptr) throw std::invalid_argument("methods: no method \"" + name + "\"");
    if (std::find(methods.begin(), methods.end(), m) == methods.end()) methods.push_back(m);
  }
  // `mode` names the run in progress reports and recordings ("on"/"off" for our method with
  // the tool loop on/off, "method_paper", a fault kind's name).
  auto run_mode = [&](const TrialMethod& method, FaultKind fault, const std::string& mode) {
    std::vector<TrialResult> results(n);
    std::vector<TrialResult> done;
    std::mutex mutex;
    int finished = 0;
    pipeline::parallel_for(
        static_cast<std::size_t>(std::max(options.jobs, 1)), n,
        [&](std::size_t) { return std::make_unique<TrialRunner>(setup); },
        [&](TrialRunner& runner, std::size_t i) {
          const int trial = static_cast<int>(i);
          const std::filesystem::path record =
              options.record_dir.empty() ? std::filesystem::path()
                                         : options.record_dir / recording_file_name(mode, trial);
          TrialResult r = runner.run(trial, trial_seed(options.seed, trial), method, fault, record,
                                     options.record_epoch_ns);
          const std::lock_guard<std::mutex> lock(mutex);
          results[i] = r;
          done.push_back(r);
          ++finished;
          if (progress) progress(mode.c_str(), finished, static_cast<int>(n), done);
        });
    return results;
  };
  const auto method_aggregate = [&](const TrialMethod& method, const std::string& mode) {
    nlohmann::json a =
        aggregate(run_mode(method, FaultKind::kNone, mode), method.task.tool_loop.enabled);
    a["method"] = method.name;
    a["description"] = method.description;
    a["task_overrides"] = method.task_overrides;
    a["perception"] = {{"rate_hz", method.perception.rate_hz},
                       {"latency_s", method.perception.latency_s}};
    return a;
  };
  const bool ours_on = needlepick->task.tool_loop.enabled;
  nlohmann::json out = method_aggregate(*needlepick, ours_on ? "on" : "off");
  out["seed"] = options.seed;
  if (options.compare_tool_loop_off && ours_on) {
    // The one switch of task.json evaluate overrides, and says so: our method again with the
    // tool loop off, to show what the loop buys.
    TrialMethod off = *needlepick;
    off.task.tool_loop.enabled = false;
    out["tool_loop_off"] = method_aggregate(off, "off");
    out["tool_loop_off"]["overrides"] = {{"tool_loop.enabled", false}};
  }
  if (!methods.empty()) {
    nlohmann::json by_name = nlohmann::json::object();
    for (const TrialMethod* m : methods) {
      if (m == needlepick) continue;
      by_name[m->name] = method_aggregate(*m, "method_" + m->name);
    }
    nlohmann::json ours = out;
    ours.erase("seed");
    ours.erase("tool_loop_off");
    by_name["needlepick"] = std::move(ours);
    out["methods"] = std::move(by_name);
  }
  if (!options.faults.empty()) {
    nlohmann::json faults = nlohmann::json::object();
    for (FaultKind kind : options.faults) {
      const std::string name(fault_kind_name(kind));
      faults[name] = fault_aggregate(run_mode(*needlepick, kind, name), kind);
    }
    out["faults"] = std::move(faults);
  }
  out["paper"] = {{"trials", 40},
                  {"grasped", 32},
                  {"missed_near", 3},
                  {"missed_far", 5},
                  {"missed_beyond_20mm", 5},
                  {"path_error_mm", {{"mean", 3.2}}},
                  {"task_time_s", {{"mean", 8.0}}}};
  return out;
}

}  // namespace needlepick::evaluation
