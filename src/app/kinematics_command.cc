#include "app/kinematics_command.h"

#include "app/data_paths.h"
#include "core/config.h"
#include "kinematics/psm_model.h"

namespace needlepick::app {
namespace {

nlohmann::json matrix_json(const Pose& X) { return to_row_major(X); }

PsmModel load_model(const Arguments& args) {
  const auto path = args.optional("robot");
  return PsmModel(load_psm_kinematics(path ? std::filesystem::path(*path)
                                           : default_psm_kinematics_path(data_paths().config)));
}

nlohmann::json fk(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"joints", "robot"});
  const std::vector<double> v = args.numbers("joints", kPsmJointCount);
  const PsmModel model = load_model(args);
  JointPositions q;
  for (int i = 0; i < kPsmJointCount; ++i) q[i] = v[static_cast<std::size_t>(i)];
  nlohmann::json out = {{"joints", q.to_array()},
                        {"measured_cp", matrix_json(model.forward(q))},
                        {"tool_tip", matrix_json(model.forward_tool_tip(q))}};
  if (Status st = model.check_limits(q); !st) out["warning"] = st.message();
  return out;
}

nlohmann::json ik(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"pose", "seed", "robot", "method"});
  const std::vector<double> m = args.numbers("pose", 16);
  std::array<double, 16> a{};
  std::copy(m.begin(), m.end(), a.begin());
  const Pose X_RK = pose_from_row_major(a);
  const PsmModel model = load_model(args);

  JointPositions seed;
  if (args.has("seed")) {
    const std::vector<double> s = args.numbers("seed", kPsmJointCount);
    for (int i = 0; i < kPsmJointCount; ++i) seed[i] = s[static_cast<std::size_t>(i)];
  } else {
    // dVRK's usual starting configuration: centred, instrument inserted 12 cm.
    seed = JointPositions{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};
  }
  const std::string method = args.optional("method").value_or("auto");
  Result<IkSolution> r = Status{StatusCode::kInternal, "no method"};
  if (method == "auto") {
    r = model.inverse(X_RK, seed);
  } else if (method == "closed_form") {
    r = model.inverse_closed_form(X_RK, seed);
  } else if (method == "dls") {
    r = model.inverse_dls(X_RK, seed);
  } else {
    throw usage_error("--method must be auto, closed_form or dls, got '" + method + "'");
  }
  if (!r) {
    if (r.status().code() == StatusCode::kInvalidArgument) {
      throw CliError("invalid_argument", "--pose: " + r.status().message(), 2);
    }
    throw status_error(r.status());
  }
  return {{"ok", true},
          {"joints", r->joints.to_array()},
          {"position_error_m", r->position_error_m},
          {"rotation_error_rad", r->rotation_error_rad},
          {"method", ik_method_name(r->method)},
          {"branch", r->branch},
          {"iterations", r->iterations}};
}

}  // namespace

std::vector<Subcommand> kinematics_commands() {
  return {
      {"kinematics fk", "needlepick kinematics fk --joints q1,q2,q3,q4,q5,q6 [--robot FILE]",
       "Forward kinematics: frame K (dVRK local/measured_cp) and the jaw tip in the RCM frame. "
       "Radians, insertion in metres.",
       fk},
      {"kinematics ik",
       "needlepick kinematics ik --pose m00,m01,...,m33 [--seed q1,...,q6] "
       "[--method auto|closed_form|dls] [--robot FILE]",
       "Inverse kinematics of a pose of frame K in R (16 numbers, row-major). Exit 1 with an "
       "error object when the pose is unreachable or unsafe.",
       ik},
  };
}

}  // namespace needlepick::app
