#include "app/evaluate_command.h"

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <limits>

#include "app/data_paths.h"
#include "app/system_config.h"
#include "control/task_config.h"
#include "evaluation/evaluation.h"
#include "evaluation/report.h"
#include "firmware_sim/arm/arm_config.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene_config.h"
#include "robot_io/robot_io_config.h"
#include "vision/vision_config.h"

namespace needlepick::app {
namespace {

nlohmann::json evaluate_command(const std::vector<std::string>& raw) {
  const Arguments args(raw,
                       {"trials", "seed", "config", "out", "jobs", "task", "vision", "scene",
                        "camera", "faults", "record", "methods"},
                       {"no-compare", "ideal"});
  evaluation::EvaluationOptions options;
  options.trials = static_cast<int>(args.integer("trials", options.trials, 1, 100000));
  options.seed =
      static_cast<std::uint64_t>(args.integer("seed", 1, 0, std::numeric_limits<long long>::max()));
  options.jobs = static_cast<int>(args.integer("jobs", 1, 1, 64));
  options.compare_tool_loop_off = !args.has("no-compare");
  if (const auto list = args.optional("methods")) {
    // Checked against the methods file once it is loaded.
    std::string item;
    for (std::size_t i = 0; i <= list->size(); ++i) {
      if (i == list->size() || (*list)[i] == ',') {
        if (item.empty()) throw usage_error("--methods: empty name in '" + *list + "'");
        options.methods.push_back(item);
        item.clear();
      } else {
        item += (*list)[i];
      }
    }
    // The methods replace the tool-loop-off comparison (the paper's method has no tool loop).
    options.compare_tool_loop_off = false;
  }
  if (const auto faults = args.optional("faults")) {
    try {
      options.faults = evaluation::parse_fault_list(*faults);
    } catch (const std::invalid_argument& e) {
      throw usage_error(std::string("--faults: ") + e.what());
    }
  }

  if (const auto dir = args.optional("record")) {
    // Checked before any trial runs: a folder that cannot be written ends the command.
    options.record_dir = *dir;
    std::error_code ec;
    std::filesystem::create_directories(options.record_dir, ec);
    if (ec)
      throw CliError("io", "--record: cannot create folder '" + *dir + "': " + ec.message(), 1);
    const std::filesystem::path probe = options.record_dir / ".needlepick-write-check";
    if (std::FILE* f = std::fopen(probe.c_str(), "wb")) {
      std::fclose(f);
      std::filesystem::remove(probe, ec);
    } else {
      throw CliError("io",
                     "--record: cannot write in folder '" + *dir + "': " + std::strerror(errno), 1);
    }
    options.record_epoch_ns =
        static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                       std::chrono::system_clock::now().time_since_epoch())
                                       .count());
  }

  const std::filesystem::path& config_dir = data_paths().config;
  const SystemConfig cfg = load_system_config(
      args.optional("config").value_or(default_system_config_path(config_dir).string()));
  if (cfg.robot_io.backend != "sim") {
    throw usage_error(
        "evaluate runs the simulated dVRK: --config must select robot_io.backend "
        "\"sim\", got \"" +
        cfg.robot_io.backend + "\"");
  }
  evaluation::SetupPaths paths;
  paths.config_dir = config_dir;
  paths.kinematics = cfg.kinematics_file;
  paths.firmware_sim = cfg.robot_io.sim.config_file.empty()
                           ? default_firmware_sim_config_path(config_dir)
                           : cfg.robot_io.sim.config_file;
  paths.scene =
      args.optional("scene").value_or(sim_world::default_scene_config_path(config_dir).string());
  paths.camera = args.optional("camera").value_or(
      sim_world::default_renderer_config_path(config_dir).string());
  paths.stereo_calibration = cfg.stereo_file;
  paths.X_EW = cfg.X_EW_file;
  paths.X_RW = cfg.X_RW_file;
  paths.vision = args.optional("vision").value_or(default_vision_config_path(config_dir).string());
  paths.task =
      args.optional("task").value_or(control::default_task_config_path(config_dir).string());
  evaluation::TrialSetup setup = evaluation::load_trial_setup(paths);
  const bool ideal = args.has("ideal");
  if (ideal) evaluation::make_ideal(setup);
  for (const std::string& name : options.methods) {
    if (evaluation::find_method(setup.methods, name) == nullptr) {
      std::string known;
      for (const evaluation::TrialMethod& m : setup.methods)
        known += (known.empty() ? "" : ", ") + m.name;
      throw usage_error("--methods: unknown method '" + name + "' (the methods file has " + known +
                        ")");
    }
  }

  std::cerr << "evaluate: " << options.trials << " trials, seed " << options.seed << ", "
            << options.jobs << " job(s)"
            << ", tool loop " << (setup.task.tool_loop.enabled ? "on" : "off")
            << (options.compare_tool_loop_off && setup.task.tool_loop.enabled ? " then off" : "");
  for (const std::string& name : options.methods) std::cerr << ", method " << name;
  if (!options.faults.empty()) {
    std::cerr << ", faults";
    for (evaluation::FaultKind k : options.faults) std::cerr << " " << fault_kind_name(k);
  }
  std::cerr << "\n";
  const auto wall_start = std::chrono::steady_clock::now();
  const evaluation::Progress progress = [](const char* mode, int done, int of,
                                           const std::vector<evaluation::TrialResult>& so_far) {
    int grasped = 0, ready = 0;
    for (const auto& r : so_far) {
      grasped += r.grasped ? 1 : 0;
      ready += r.suture_ready ? 1 : 0;
    }
    const evaluation::TrialResult& last = so_far.back();
    const std::string m(mode);
    const std::string label = m == "on" || m == "off"    ? "tool loop " + m
                              : m.starts_with("method_") ? "method " + m.substr(7)
                                                         : "fault " + m;
    std::cerr << "evaluate [" << label << "] trial " << done << "/" << of << ": #" << last.trial
              << " " << last.outcome << " (" << last.reason << ")"
              << ", grasped " << grasped << "/" << done << ", suture-ready " << ready << "/" << done
              << "\n";
  };
  nlohmann::json results = evaluation::evaluate(setup, options, progress);
  if (!options.record_dir.empty()) {
    // Every trial's file, or why it could not be written.
    int files = 0, failed = 0;
    const auto count = [&](const nlohmann::json& trials) {
      for (const nlohmann::json& t : trials) {
        if (!t.contains("recording")) continue;
        if (t["recording"].is_string()) {
          ++files;
        } else {
          ++failed;
        }
      }
    };
    count(results["trial_results"]);
    if (results.contains("tool_loop_off")) count(results["tool_loop_off"]["trial_results"]);
    if (results.contains("methods")) {
      for (const auto& [name, m] : results["methods"].items()) {
        if (name != "needlepick") count(m["trial_results"]);
      }
    }
    if (results.contains("faults")) {
      for (const auto& [kind, f] : results["faults"].items()) count(f["trial_results"]);
    }
    results["recordings"] = {
        {"dir", options.record_dir.string()}, {"files", files}, {"failed", failed}};
  }
  results["world"] = ideal ? "ideal" : "realistic";
  results["wall_time_s"] =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  results["jobs"] = options.jobs;
  if (const auto out = args.optional("out")) {
    evaluation::write_report(results, *out);
    results["out"] = *out;
  }
  return results;
}

}  // namespace

std::vector<Subcommand> evaluate_commands() {
  return {
      {"evaluate",
       "needlepick evaluate [--trials N] [--seed S] [--config FILE] [--out DIR] [--jobs N] "
       "[--no-compare] [--faults LIST|all] [--methods paper,needlepick] [--ideal] [--task FILE] "
       "[--vision FILE] [--scene FILE] [--camera FILE] [--record DIR]",
       "The paper's protocol in lock-step simulation: per trial the assistant moves the needle "
       "to a random pose and holds it; the tool follows, approaches, grasps and returns. Runs "
       "every trial with task.json as it is and, when its tool loop is on (unless --no-compare "
       "or --methods), again with the tool loop off; --methods runs the named methods of "
       "config/evaluation/methods.json on the same trial seeds, reported under \"methods\"; "
       "--ideal switches every error model of the simulated world off (the shipped config has "
       "them on); --faults runs N more "
       "trials per fault kind (occlusion, marker_lost, frame_drop, freeze, latency, desync, "
       "kinematic_bias, needle_moves) and reports them under \"faults\"; prints the aggregate "
       "and per-trial results; --out DIR writes report.md, report.json and SVG plots. Progress "
       "on stderr. --record DIR writes one MCAP file per trial (the live Foxglove channels, on the "
       "simulated clock), named in each trial's result. Defaults: 40 trials, seed 1, the "
       "simulated system config, 1 job.",
       evaluate_command},
  };
}

}  // namespace needlepick::app
