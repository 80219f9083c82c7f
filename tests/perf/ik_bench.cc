// ik_bench: solve time and success rate of needlepick's PSM inverse kinematics (closed form,
// damped least squares, the combined `inverse`) side by side with Orocos KDL's
// ChainIkSolverPos_LMA and ChainIkSolverPos_NR_JL on the same chain, the same poses and the same
// seeds, in one process. Reports figures as one JSON object on stdout; never a verdict.
//
//   ik_bench [--poses N] [--seed S] [--config FILE]
//
// Goals are FK(q) for q uniform within the joint limits (insertion >= 0.05 m), so every goal is
// reachable within limits. A solve succeeds when FK(solution) reproduces the goal within the
// config's acceptance (1e-6 m, 1e-6 rad), whatever the solver itself reported.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainiksolverpos_lma.hpp>
#include <kdl/chainiksolverpos_nr_jl.hpp>
#include <kdl/chainiksolvervel_pinv.hpp>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "kdl_psm_chain.h"
#include "kinematics/psm_model.h"
#include "support/shipped_config.h"

using namespace needlepick;
using Json = nlohmann::ordered_json;

namespace {

// dVRK home: shaft straight down through the RCM, 12 cm inserted.
const JointPositions kHomeSeed{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};
// "Nearby" seed = goal joints + uniform noise of this half-width: a few servo periods of motion
// (at 1500 Hz even 1 rad/s moves 0.7 mrad per tick), generous so that it is not trivial.
constexpr double kNearbyNoise_rad = 0.02;
constexpr double kNearbyNoise_m = 0.002;
constexpr double kMinInsertion_m = 0.05;
constexpr int kWarmupSolves = 500;

struct Options {
  int poses = 10000;
  std::uint64_t seed = 1;
  std::filesystem::path config = default_psm_kinematics_path(shipped_config_dir());
};

struct Goal {
  JointPositions q;  // the joints that generated the goal
  Pose X_RK;
  KDL::Frame F_RK;
  JointPositions nearby_seed;
  KDL::JntArray nearby_seed_kdl;
};

enum class SeedKind { kHome, kNearby };

// What one solve returned: joints (if any) and the solver's own verdict.
struct Attempt {
  std::optional<JointPositions> joints;
  std::string reported;  // "ok" or the failure (status slug / KDL return code)
};

struct Stats {
  double mean = 0.0;
  double median = 0.0;
  double p99 = 0.0;
  double max = 0.0;
};

Stats summarize(std::vector<double> v) {
  Stats s;
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  double sum = 0.0;
  for (double x : v) sum += x;
  const std::size_t n = v.size();
  s.mean = sum / static_cast<double>(n);
  s.median = n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  const auto p99_index = static_cast<std::size_t>(std::ceil(0.99 * static_cast<double>(n))) - 1;
  s.p99 = v[std::min(p99_index, n - 1)];
  s.max = v.back();
  return s;
}

Json to_json(const Stats& s) {
  return {{"mean", s.mean}, {"median", s.median}, {"p99", s.p99}, {"max", s.max}};
}

double rate(long count, std::size_t total) {
  return total == 0 ? 0.0 : static_cast<double>(count) / static_cast<double>(total);
}

// A solver that ignores limits may return a revolute joint 2π away from an allowed value; this
// is the solution a caller could still use after wrapping, so the benchmark counts it separately.
JointPositions fold_revolute_into_limits(const PsmKinematicsConfig& c, JointPositions q) {
  for (int i = 0; i < kPsmJointCount; ++i) {
    const DhRow& row = c.joints[static_cast<std::size_t>(i)];
    if (row.type != JointType::kRevolute) continue;
    const double mid = 0.5 * (row.lower + row.upper);
    q[i] = nearest_equivalent_angle(q[i], mid);
  }
  return q;
}

// Runs `solve(goal, seed_kind)` on every goal, timing only the solver call, and evaluates the
// outcome with needlepick's FK (the KDL chain's FK equals it; kinematics_kdl_test).
template <typename Solve>
Json run(const std::string& name, const Json& parameters, SeedKind seed_kind,
         const std::vector<Goal>& goals, const PsmModel& model, Solve&& solve) {
  using Clock = std::chrono::steady_clock;
  const std::size_t warmup = std::min(goals.size(), static_cast<std::size_t>(kWarmupSolves));
  for (std::size_t i = 0; i < warmup; ++i) (void)solve(goals[i], seed_kind);

  const PsmKinematicsConfig& c = model.config();
  std::vector<double> times_us;
  times_us.reserve(goals.size());
  std::vector<double> pos_ok, rot_ok, pos_all, rot_all;
  std::map<std::string, long> reported;
  // Out-of-limit successes, by joint (a solution may count under several joints).
  std::map<std::string, long> violations;
  long successes = 0, within_limits = 0, within_limits_mod_2pi = 0, within_limits_and_rcm = 0;
  for (const Goal& goal : goals) {
    const auto t0 = Clock::now();
    const Attempt a = solve(goal, seed_kind);
    const auto t1 = Clock::now();
    times_us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    ++reported[a.reported];
    if (!a.joints) continue;
    const Pose X = model.forward(*a.joints);
    const double pos = (X.translation() - goal.X_RK.translation()).norm();
    const double rot = rotation_angle_between(X.linear(), goal.X_RK.linear());
    pos_all.push_back(pos);
    rot_all.push_back(rot);
    if (!(pos <= c.acceptance_position_m && rot <= c.acceptance_rotation_rad)) continue;
    ++successes;
    pos_ok.push_back(pos);
    rot_ok.push_back(rot);
    if (!model.check_limits(*a.joints)) {
      for (int i = 0; i < kPsmJointCount; ++i) {
        const DhRow& row = c.joints[static_cast<std::size_t>(i)];
        if ((*a.joints)[i] < row.lower || (*a.joints)[i] > row.upper) ++violations[row.name];
      }
      if (model.check_limits(fold_revolute_into_limits(c, *a.joints))) ++within_limits_mod_2pi;
      continue;
    }
    ++within_limits;
    ++within_limits_mod_2pi;
    if (model.check_rcm(*a.joints)) ++within_limits_and_rcm;
  }

  Json reported_json = Json::object();
  for (const auto& [label, count] : reported) reported_json[label] = count;
  Json violations_json = Json::object();
  for (const auto& [joint, count] : violations) violations_json[joint] = count;
  const Stats pos_ok_s = summarize(pos_ok), rot_ok_s = summarize(rot_ok);
  return {
      {"name", name},
      {"seed", seed_kind == SeedKind::kHome ? "home" : "nearby"},
      {"parameters", parameters},
      {"success_rate", rate(successes, goals.size())},
      {"success_within_limits_rate", rate(within_limits, goals.size())},
      {"success_within_limits_and_rcm_rate", rate(within_limits_and_rcm, goals.size())},
      {"success_within_limits_modulo_2pi_rate", rate(within_limits_mod_2pi, goals.size())},
      {"limit_violations_of_successes", violations_json},
      {"time_us", to_json(summarize(times_us))},
      {"residual_of_successes",
       {{"mean_position_m", pos_ok_s.mean},
        {"max_position_m", pos_ok_s.max},
        {"mean_rotation_rad", rot_ok_s.mean},
        {"max_rotation_rad", rot_ok_s.max}}},
      {"residual_of_all_returned",
       {{"count", pos_all.size()},
        {"mean_position_m", summarize(pos_all).mean},
        {"mean_rotation_rad", summarize(rot_all).mean}}},
      {"reported", reported_json},
  };
}

std::vector<Goal> make_goals(const PsmModel& model, int count, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const PsmKinematicsConfig& c = model.config();
  std::vector<Goal> goals;
  goals.reserve(static_cast<std::size_t>(count));
  for (int n = 0; n < count; ++n) {
    Goal g;
    for (int i = 0; i < kPsmJointCount; ++i) {
      const DhRow& row = c.joints[static_cast<std::size_t>(i)];
      const double lo = i == kInsertionJoint ? std::max(row.lower, kMinInsertion_m) : row.lower;
      g.q[i] = std::uniform_real_distribution<double>(lo, row.upper)(rng);
    }
    for (int i = 0; i < kPsmJointCount; ++i) {
      const double h = i == kInsertionJoint ? kNearbyNoise_m : kNearbyNoise_rad;
      g.nearby_seed[i] = g.q[i] + std::uniform_real_distribution<double>(-h, h)(rng);
    }
    // Every solver gets the same seed, and a seed a servo loop could hold: within limits.
    g.nearby_seed = model.clamp_to_limits(g.nearby_seed);
    g.nearby_seed_kdl = to_kdl(g.nearby_seed);
    g.X_RK = model.forward(g.q);
    g.F_RK = to_kdl(g.X_RK);
    goals.push_back(std::move(g));
  }
  return goals;
}

Attempt from_result(const Result<IkSolution>& r) {
  if (!r) return {std::nullopt, std::string(status_slug(r.status().code()))};
  return {r->joints, "ok"};
}

// KDL returns its best joints even when it reports failure; they are judged like any other.
Attempt from_kdl_result(int rc, const KDL::JntArray& q) {
  return {from_kdl(q), rc == 0 ? std::string("ok") : "rc " + std::to_string(rc)};
}

[[noreturn]] void fail_usage(const std::string& message) {
  std::cout << Json{{"error", {{"code", "invalid_argument"}, {"message", message}}}}.dump() << "\n";
  std::exit(2);
}

Options parse_options(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::cout << "usage: ik_bench [--poses N] [--seed S] [--config FILE]\n";
      std::exit(0);
    }
    if (arg != "--poses" && arg != "--seed" && arg != "--config") {
      fail_usage("unknown argument " + arg);
    }
    if (i + 1 >= argc) fail_usage(arg + " needs a value");
    const std::string value = argv[++i];
    try {
      std::size_t used = 0;
      if (arg == "--poses") {
        const long n = std::stol(value, &used);
        if (used != value.size() || n < 1 || n > 10'000'000) throw std::out_of_range("poses");
        o.poses = static_cast<int>(n);
      } else if (arg == "--seed") {
        if (!value.empty() && value.front() == '-') throw std::out_of_range("seed");
        o.seed = std::stoull(value, &used);
        if (used != value.size()) throw std::out_of_range("seed");
      } else {
        o.config = value;
      }
    } catch (const std::logic_error&) {
      fail_usage(arg + ": bad value '" + value + "'");
    }
  }
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  const Options options = parse_options(argc, argv);
  PsmKinematicsConfig config;
  try {
    config = load_psm_kinematics(options.config);
  } catch (const std::exception& e) {
    std::cout << Json{{"error", {{"code", "config"}, {"message", e.what()}}}}.dump() << "\n";
    return 1;
  }
  const PsmModel model(config);
  const std::vector<Goal> goals = make_goals(model, options.poses, options.seed);

  const KDL::Chain chain = make_kdl_psm_chain(config);
  const KDL::JntArray home_kdl = to_kdl(kHomeSeed);
  const auto kdl_seed = [&](const Goal& g, SeedKind s) -> const KDL::JntArray& {
    return s == SeedKind::kHome ? home_kdl : g.nearby_seed_kdl;
  };
  const auto seed_of = [&](const Goal& g, SeedKind s) -> const JointPositions& {
    return s == SeedKind::kHome ? kHomeSeed : g.nearby_seed;
  };

  // LMA tuned to this problem: unit weights (m and rad mixed as in our DLS) and a task-space
  // tolerance of 1e-9 so that convergence means acceptance. The defaults are what a ROS user
  // gets: rotation weighted 0.01 and a 1e-5 tolerance, sized for industrial arms.
  constexpr double kLmaEps = 1e-9;
  constexpr int kLmaMaxIterations = 500;
  constexpr double kLmaEpsJoints = 1e-15;
  const Eigen::Matrix<double, 6, 1> lma_weights = Eigen::Matrix<double, 6, 1>::Ones();
  KDL::ChainIkSolverPos_LMA lma(chain, lma_weights, kLmaEps, kLmaMaxIterations, kLmaEpsJoints);
  KDL::ChainIkSolverPos_LMA lma_defaults(chain);
  // NR_JL with its pseudo-inverse velocity solver; it clamps to the limits after every step.
  constexpr double kNrEps = 1e-9;
  constexpr unsigned int kNrMaxIterations = 500;
  KDL::ChainFkSolverPos_recursive nr_fk(chain);
  KDL::ChainIkSolverVel_pinv nr_vel(chain);
  KDL::ChainIkSolverPos_NR_JL nr_jl(chain, kdl_lower_limits(config), kdl_upper_limits(config),
                                    nr_fk, nr_vel, kNrMaxIterations, kNrEps);
  KDL::JntArray q_out(chain.getNrOfJoints());

  const Json ours = {{"dls_damping", config.dls.damping},
                     {"dls_max_iterations", config.dls.max_iterations},
                     {"dls_max_step", config.dls.max_step},
                     {"dls_position_tolerance_m", config.dls.position_tolerance_m},
                     {"dls_rotation_tolerance_rad", config.dls.rotation_tolerance_rad}};
  const Json lma_params = {{"L", {1, 1, 1, 1, 1, 1}},
                           {"eps", kLmaEps},
                           {"maxiter", kLmaMaxIterations},
                           {"eps_joints", kLmaEpsJoints}};
  const Json lma_default_params = {
      {"L", {1, 1, 1, 0.01, 0.01, 0.01}}, {"eps", 1e-5}, {"maxiter", 500}, {"eps_joints", 1e-15}};
  const Json nr_params = {{"eps", kNrEps},
                          {"maxiter", kNrMaxIterations},
                          {"velocity_solver", "ChainIkSolverVel_pinv (defaults)"},
                          {"joint_limits", true}};

  Json solvers = Json::array();
  for (SeedKind s : {SeedKind::kHome, SeedKind::kNearby}) {
    solvers.push_back(run("needlepick inverse_closed_form", Json::object(), s, goals, model,
                          [&](const Goal& g, SeedKind k) {
                            return from_result(model.inverse_closed_form(g.X_RK, seed_of(g, k)));
                          }));
  }
  for (SeedKind s : {SeedKind::kHome, SeedKind::kNearby}) {
    solvers.push_back(
        run("needlepick inverse_dls", ours, s, goals, model, [&](const Goal& g, SeedKind k) {
          return from_result(model.inverse_dls(g.X_RK, seed_of(g, k)));
        }));
  }
  for (SeedKind s : {SeedKind::kHome, SeedKind::kNearby}) {
    solvers.push_back(run("needlepick inverse (closed form, DLS polish/fallback)", ours, s, goals,
                          model, [&](const Goal& g, SeedKind k) {
                            return from_result(model.inverse(g.X_RK, seed_of(g, k)));
                          }));
  }
  for (SeedKind s : {SeedKind::kHome, SeedKind::kNearby}) {
    solvers.push_back(run("KDL ChainIkSolverPos_LMA", lma_params, s, goals, model,
                          [&](const Goal& g, SeedKind k) {
                            const int rc = lma.CartToJnt(kdl_seed(g, k), g.F_RK, q_out);
                            return from_kdl_result(rc, q_out);
                          }));
  }
  solvers.push_back(run("KDL ChainIkSolverPos_LMA (library defaults)", lma_default_params,
                        SeedKind::kHome, goals, model, [&](const Goal& g, SeedKind k) {
                          const int rc = lma_defaults.CartToJnt(kdl_seed(g, k), g.F_RK, q_out);
                          return from_kdl_result(rc, q_out);
                        }));
  for (SeedKind s : {SeedKind::kHome, SeedKind::kNearby}) {
    solvers.push_back(run("KDL ChainIkSolverPos_NR_JL", nr_params, s, goals, model,
                          [&](const Goal& g, SeedKind k) {
                            const int rc = nr_jl.CartToJnt(kdl_seed(g, k), g.F_RK, q_out);
                            return from_kdl_result(rc, q_out);
                          }));
  }

  const Json report = {
      {"benchmark", "ik_bench"},
      {"robot", config.name},
      {"poses", options.poses},
      {"seed", options.seed},
      {"goal_joints",
       {{"distribution", "uniform within limits"}, {"min_insertion_m", kMinInsertion_m}}},
      {"home_seed", kHomeSeed.to_array()},
      {"nearby_seed_noise", {{"revolute_rad", kNearbyNoise_rad}, {"insertion_m", kNearbyNoise_m}}},
      {"acceptance",
       {{"position_m", config.acceptance_position_m},
        {"rotation_rad", config.acceptance_rotation_rad}}},
      {"timer", "std::chrono::steady_clock around each solver call"},
      {"warmup_solves_per_solver", std::min(options.poses, kWarmupSolves)},
      {"compiler", __VERSION__},
#ifdef NDEBUG
      {"assertions", false},
#else
      {"assertions", true},
#endif
      {"solvers", solvers},
  };
  std::cout << report.dump(2) << "\n";
  return 0;
}
