#include "app/calibrate_command.h"

#include "calibration/absolute_orientation.h"
#include "calibration/transform_file.h"
#include "core/config.h"

namespace needlepick::app {
namespace {

std::vector<PointPair> load_pairs(const std::filesystem::path& path) {
  const nlohmann::json doc = load_json_file(path);
  ConfigReader root(doc, path.string());
  std::vector<PointPair> pairs;
  for (ConfigReader& p : root.objects("pairs")) {
    const auto robot = p.fixed_numbers<3>("robot");
    const auto workspace = p.fixed_numbers<3>("workspace");
    p.finish();
    pairs.push_back({Vector3(robot[0], robot[1], robot[2]),
                     Vector3(workspace[0], workspace[1], workspace[2])});
  }
  root.finish();
  return pairs;
}

nlohmann::json register_command(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"pairs", "out", "inlier-threshold"});
  const std::filesystem::path pairs_path = args.required("pairs");
  const std::filesystem::path out = args.required("out");
  RobustRegistrationOptions options;
  if (const auto t = args.optional("inlier-threshold")) {
    const std::vector<double> v = parse_number_list(*t, "--inlier-threshold");
    if (v.size() != 1 || v[0] <= 0.0 || v[0] > 0.1) {
      throw usage_error("--inlier-threshold must be one length in metres in (0, 0.1]");
    }
    options.inlier_threshold_m = v[0];
  }
  const std::vector<PointPair> pairs = load_pairs(pairs_path);
  // Robot points are p_R, workspace points p_W: registering A = R onto B = W gives X_RW.
  const Result<RegistrationResult> r = register_points(pairs, options);
  if (!r) throw CliError("invalid_argument", pairs_path.string() + ": " + r.status().message(), 1);
  save_transform(out, "X_RW", r->X_AB,
                 {{"rms_m", r->rms_m},
                  {"max_m", r->max_m},
                  {"inliers", static_cast<double>(r->inliers.size())},
                  {"pairs", static_cast<double>(pairs.size())}});
  return {{"X_RW", to_row_major(r->X_AB)},
          {"rms_m", r->rms_m},
          {"max_m", r->max_m},
          {"inliers", r->inliers.size()},
          {"outliers", r->outliers},
          {"residuals_m", r->residuals_m},
          {"out", out.string()}};
}

}  // namespace

std::vector<Subcommand> calibrate_commands() {
  return {
      {"calibrate register",
       "needlepick calibrate register --pairs FILE --out FILE [--inlier-threshold METRES]",
       "Robot base vs workspace X_RW from tool-tip/board-corner pairs "
       "({\"pairs\":[{\"robot\":[x,y,z],\"workspace\":[x,y,z]},…]}) by Horn's closed-form "
       "absolute orientation, robust to gross outliers; writes OpenCV YAML with node X_RW.",
       register_command},
  };
}

}  // namespace needlepick::app
