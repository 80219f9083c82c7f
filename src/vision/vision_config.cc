#include "vision/vision_config.h"

#include <stdexcept>

#include "core/config.h"

namespace needlepick {
namespace {

constexpr const char* kSchemaName = "vision.schema.json";
constexpr int kVersion = 1;

}  // namespace

NeedleModelConfig parse_needle_config(ConfigReader r) {
  NeedleModelConfig c;
  c.arc_length_m = r.number("arc_length_m", c.arc_length_m, 1e-3, 0.2);
  c.arc_fraction = r.number("arc_fraction", c.arc_fraction, 0.05, 1.0);
  c.wire_diameter_m = r.number("wire_diameter_m", c.wire_diameter_m, 1e-5, 0.01);
  if (r.has("marker_arc_fractions")) {
    c.marker_arc_fractions = r.fixed_numbers<kMarkerCount>("marker_arc_fractions");
  }
  c.marker_band_length_m = r.number("marker_band_length_m", c.marker_band_length_m, 1e-4, 0.05);
  c.grasp_arc_fraction = r.number("grasp_arc_fraction", c.grasp_arc_fraction, 0.0, 1.0);
  r.finish();
  try {
    const NeedleModel check(c);
  } catch (const std::invalid_argument& e) {
    // NeedleModel reports "needle model: <field>: <problem>"; name the field in the file.
    const std::string what = e.what();
    const std::string prefix = "needle model: ";
    const std::size_t colon = what.find(": ", prefix.size());
    if (what.rfind(prefix, 0) == 0 && colon != std::string::npos) {
      r.fail(what.substr(prefix.size(), colon - prefix.size()), what.substr(colon + 2));
    }
    r.fail("marker_arc_fractions", what);
  }
  return c;
}

namespace {

MarkerDetectorConfig parse_detector(ConfigReader r) {
  MarkerDetectorConfig c;
  c.hue_min_deg = r.number("hue_min_deg", c.hue_min_deg, 0.0, 360.0);
  c.hue_max_deg = r.number("hue_max_deg", c.hue_max_deg, 0.0, 360.0);
  if (c.hue_max_deg <= c.hue_min_deg) r.fail("hue_max_deg", "must exceed hue_min_deg");
  c.saturation_min = r.number("saturation_min", c.saturation_min, 0.0, 1.0);
  c.saturation_max = r.number("saturation_max", c.saturation_max, 0.0, 1.0);
  if (c.saturation_max <= c.saturation_min) r.fail("saturation_max", "must exceed saturation_min");
  c.value_min = r.number("value_min", c.value_min, 0.0, 1.0);
  c.value_max = r.number("value_max", c.value_max, 0.0, 1.0);
  if (c.value_max <= c.value_min) r.fail("value_max", "must exceed value_min");
  c.open_kernel_px = r.integer("open_kernel_px", c.open_kernel_px, 0, 15);
  c.close_kernel_px = r.integer("close_kernel_px", c.close_kernel_px, 0, 15);
  c.min_area_px = r.number("min_area_px", c.min_area_px, 1.0, 1e6);
  c.max_area_px = r.number("max_area_px", c.max_area_px, 1.0, 1e7);
  if (c.max_area_px <= c.min_area_px) r.fail("max_area_px", "must exceed min_area_px");
  c.min_fill_ratio = r.number("min_fill_ratio", c.min_fill_ratio, 0.0, 1.0);
  c.max_elongation = r.number("max_elongation", c.max_elongation, 1.0, 1000.0);
  c.min_greenness = r.number("min_greenness", c.min_greenness, 0.0, 0.99);
  c.max_blobs = r.integer("max_blobs", c.max_blobs, 1, 64);
  r.finish();
  return c;
}

MarkerTrackerConfig parse_tracker(ConfigReader r) {
  MarkerTrackerConfig c;
  c.initialisation = r.choice("initialisation", {"automatic", "manual"}, c.initialisation);
  c.window_margin_px = r.number("window_margin_px", c.window_margin_px, 0.0, 500.0);
  c.window_sigma_scale = r.number("window_sigma_scale", c.window_sigma_scale, 0.0, 20.0);
  c.max_window_half_px = r.number("max_window_half_px", c.max_window_half_px, 4.0, 5000.0);
  c.max_coast_frames = r.integer("max_coast_frames", c.max_coast_frames, 0, 1000);
  c.acceleration_noise_px_s2 =
      r.number("acceleration_noise_px_s2", c.acceleration_noise_px_s2, 1e-3, 1e7);
  c.measurement_noise_px = r.number("measurement_noise_px", c.measurement_noise_px, 1e-4, 100.0);
  c.initial_velocity_std_px_s =
      r.number("initial_velocity_std_px_s", c.initial_velocity_std_px_s, 1e-3, 1e6);
  c.gate_px = r.number("gate_px", c.gate_px, 0.1, 5000.0);
  c.epipolar_tolerance_px = r.number("epipolar_tolerance_px", c.epipolar_tolerance_px, 0.01, 100.0);
  c.distance_tolerance_m = r.number("distance_tolerance_m", c.distance_tolerance_m, 1e-5, 0.02);
  c.identity_memory_s = r.number("identity_memory_s", c.identity_memory_s, 0.0, 60.0);
  c.identity_memory_gate_m =
      r.number("identity_memory_gate_m", c.identity_memory_gate_m, 1e-4, 0.1);
  c.reacquire_half_px = r.number("reacquire_half_px", c.reacquire_half_px, 4.0, 5000.0);
  c.full_search_every_frames =
      r.integer("full_search_every_frames", c.full_search_every_frames, 1, 1000);
  c.truncation_length_ratio =
      r.number("truncation_length_ratio", c.truncation_length_ratio, 0.0, 1.0);
  c.nominal_frame_period_s =
      r.number("nominal_frame_period_s", c.nominal_frame_period_s, 1e-4, 1.0);
  r.finish();
  return c;
}

TriangulatorConfig parse_triangulator(ConfigReader r) {
  TriangulatorConfig c;
  c.max_reprojection_error_px =
      r.number("max_reprojection_error_px", c.max_reprojection_error_px, 0.01, 100.0);
  c.min_depth_m = r.number("min_depth_m", c.min_depth_m, 0.0, 10.0);
  c.max_depth_m = r.number("max_depth_m", c.max_depth_m, 0.0, 10.0);
  if (c.max_depth_m <= c.min_depth_m) r.fail("max_depth_m", "must exceed min_depth_m");
  c.max_jump_m = r.number("max_jump_m", c.max_jump_m, 1e-5, 1.0);
  c.jump_memory_s = r.number("jump_memory_s", c.jump_memory_s, 0.0, 60.0);
  c.jump_reset_frames = r.integer("jump_reset_frames", c.jump_reset_frames, 1, 1000);
  r.finish();
  return c;
}

NeedleEstimatorConfig parse_estimator(ConfigReader r) {
  NeedleEstimatorConfig c;
  c.max_fit_residual_m = r.number("max_fit_residual_m", c.max_fit_residual_m, 1e-6, 0.05);
  c.doubtful_fit_residual_m =
      r.number("doubtful_fit_residual_m", c.doubtful_fit_residual_m, 1e-6, 0.05);
  if (c.doubtful_fit_residual_m > c.max_fit_residual_m) {
    r.fail("doubtful_fit_residual_m", "must not exceed max_fit_residual_m");
  }
  c.measurement_std_floor_m =
      r.number("measurement_std_floor_m", c.measurement_std_floor_m, 1e-7, 0.01);
  c.partial_max_age_s = r.number("partial_max_age_s", c.partial_max_age_s, 0.0, 60.0);
  c.single_marker_max_age_s =
      r.number("single_marker_max_age_s", c.single_marker_max_age_s, 0.0, 60.0);
  c.position_walk_m_per_sqrt_s =
      r.number("position_walk_m_per_sqrt_s", c.position_walk_m_per_sqrt_s, 1e-6, 1.0);
  c.rotation_walk_rad_per_sqrt_s =
      r.number("rotation_walk_rad_per_sqrt_s", c.rotation_walk_rad_per_sqrt_s, 1e-4, 10.0);
  c.position_alpha = r.number("position_alpha", c.position_alpha, 1e-3, 1.0);
  c.position_beta = r.number("position_beta", c.position_beta, 0.0, 0.999);
  c.rotation_alpha = r.number("rotation_alpha", c.rotation_alpha, 1e-3, 1.0);
  c.rotation_beta = r.number("rotation_beta", c.rotation_beta, 0.0, 0.999);
  c.outlier_position_m = r.number("outlier_position_m", c.outlier_position_m, 1e-5, 1.0);
  c.outlier_angle_rad = r.number("outlier_angle_rad", c.outlier_angle_rad, 1e-4, 3.2);
  c.outlier_reset_frames = r.integer("outlier_reset_frames", c.outlier_reset_frames, 1, 1000);
  c.forget_after_s = r.number("forget_after_s", c.forget_after_s, 1e-3, 3600.0);
  c.use_images = r.boolean("use_images", c.use_images);
  c.inconsistent_marker_m = r.number("inconsistent_marker_m", c.inconsistent_marker_m, 0.0, 0.05);
  {
    ConfigReader f = r.optional_object("image_fit");
    ImagePoseFitConfig& g = c.image_fit;
    g.centroid_std_px = f.number("centroid_std_px", g.centroid_std_px, 1e-3, 100.0);
    g.axis_std_floor_rad = f.number("axis_std_floor_rad", g.axis_std_floor_rad, 1e-4, 3.2);
    g.min_axis_length_px = f.number("min_axis_length_px", g.min_axis_length_px, 0.0, 1000.0);
    g.outlier_sigma = f.number("outlier_sigma", g.outlier_sigma, 0.5, 1000.0);
    g.iterations = f.integer("iterations", g.iterations, 1, 50);
    g.wire_samples = f.integer("wire_samples", g.wire_samples, 0, 64);
    g.wire_band_clearance = f.number("wire_band_clearance", g.wire_band_clearance, 0.0, 0.49);
    g.wire_search_px = f.number("wire_search_px", g.wire_search_px, 1.0, 100.0);
    g.wire_min_contrast = f.number("wire_min_contrast", g.wire_min_contrast, 0.1, 255.0);
    g.wire_std_px = f.number("wire_std_px", g.wire_std_px, 1e-3, 100.0);
    f.finish();
  }
  r.finish();
  return c;
}

FrameCheckConfig parse_frame_check(ConfigReader r) {
  FrameCheckConfig c;
  c.max_identical_frames = r.integer("max_identical_frames", c.max_identical_frames, 0, 1000);
  c.sampled_rows = r.integer("sampled_rows", c.sampled_rows, 1, 4096);
  c.max_stereo_skew_s = r.number("max_stereo_skew_s", c.max_stereo_skew_s, 0.0, 10.0);
  r.finish();
  return c;
}

}  // namespace

std::filesystem::path default_vision_config_path(const std::filesystem::path& config_dir) {
  return config_dir / "vision" / "vision.json";
}

std::filesystem::path default_stereo_calibration_path(const std::filesystem::path& config_dir) {
  return config_dir / "cameras" / "sim_endoscope.yaml";
}

VisionConfig load_vision_config(const std::filesystem::path& path) {
  return parse_vision_config(load_json_file(path), path.string());
}

VisionConfig parse_vision_config(const nlohmann::json& doc, const std::string& file) {
  ConfigReader root(doc, file);
  root.check_header(kSchemaName, kVersion);
  VisionConfig c;
  c.needle = parse_needle_config(root.optional_object("needle"));
  c.detector = parse_detector(root.optional_object("detector"));
  c.tracker = parse_tracker(root.optional_object("tracker"));
  c.triangulator = parse_triangulator(root.optional_object("triangulator"));
  c.estimator = parse_estimator(root.optional_object("estimator"));
  c.frame_check = parse_frame_check(root.optional_object("frame_check"));
  root.finish();
  return c;
}

nlohmann::json to_json(const VisionConfig& c) {
  nlohmann::json j;
  j["$schema"] = std::string("../schemas/") + kSchemaName;
  j["version"] = kVersion;
  const NeedleModelConfig& n = c.needle;
  j["needle"] = {{"arc_length_m", n.arc_length_m},
                 {"arc_fraction", n.arc_fraction},
                 {"wire_diameter_m", n.wire_diameter_m},
                 {"marker_arc_fractions", n.marker_arc_fractions},
                 {"marker_band_length_m", n.marker_band_length_m},
                 {"grasp_arc_fraction", n.grasp_arc_fraction}};
  const MarkerDetectorConfig& d = c.detector;
  j["detector"] = {{"hue_min_deg", d.hue_min_deg},       {"hue_max_deg", d.hue_max_deg},
                   {"saturation_min", d.saturation_min}, {"saturation_max", d.saturation_max},
                   {"value_min", d.value_min},           {"value_max", d.value_max},
                   {"open_kernel_px", d.open_kernel_px}, {"close_kernel_px", d.close_kernel_px},
                   {"min_area_px", d.min_area_px},       {"max_area_px", d.max_area_px},
                   {"min_fill_ratio", d.min_fill_ratio}, {"max_elongation", d.max_elongation},
                   {"min_greenness", d.min_greenness},   {"max_blobs", d.max_blobs}};
  const MarkerTrackerConfig& t = c.tracker;
  j["tracker"] = {{"initialisation", t.initialisation},
                  {"window_margin_px", t.window_margin_px},
                  {"window_sigma_scale", t.window_sigma_scale},
                  {"max_window_half_px", t.max_window_half_px},
                  {"max_coast_frames", t.max_coast_frames},
                  {"acceleration_noise_px_s2", t.acceleration_noise_px_s2},
                  {"measurement_noise_px", t.measurement_noise_px},
                  {"initial_velocity_std_px_s", t.initial_velocity_std_px_s},
                  {"gate_px", t.gate_px},
                  {"epipolar_tolerance_px", t.epipolar_tolerance_px},
                  {"distance_tolerance_m", t.distance_tolerance_m},
                  {"identity_memory_s", t.identity_memory_s},
                  {"identity_memory_gate_m", t.identity_memory_gate_m},
                  {"reacquire_half_px", t.reacquire_half_px},
                  {"full_search_every_frames", t.full_search_every_frames},
                  {"truncation_length_ratio", t.truncation_length_ratio},
                  {"nominal_frame_period_s", t.nominal_frame_period_s}};
  const TriangulatorConfig& g = c.triangulator;
  j["triangulator"] = {{"max_reprojection_error_px", g.max_reprojection_error_px},
                       {"min_depth_m", g.min_depth_m},
                       {"max_depth_m", g.max_depth_m},
                       {"max_jump_m", g.max_jump_m},
                       {"jump_memory_s", g.jump_memory_s},
                       {"jump_reset_frames", g.jump_reset_frames}};
  const NeedleEstimatorConfig& e = c.estimator;
  j["estimator"] = {{"max_fit_residual_m", e.max_fit_residual_m},
                    {"doubtful_fit_residual_m", e.doubtful_fit_residual_m},
                    {"measurement_std_floor_m", e.measurement_std_floor_m},
                    {"partial_max_age_s", e.partial_max_age_s},
                    {"single_marker_max_age_s", e.single_marker_max_age_s},
                    {"position_walk_m_per_sqrt_s", e.position_walk_m_per_sqrt_s},
                    {"rotation_walk_rad_per_sqrt_s", e.rotation_walk_rad_per_sqrt_s},
                    {"position_alpha", e.position_alpha},
                    {"position_beta", e.position_beta},
                    {"rotation_alpha", e.rotation_alpha},
                    {"rotation_beta", e.rotation_beta},
                    {"outlier_position_m", e.outlier_position_m},
                    {"outlier_angle_rad", e.outlier_angle_rad},
                    {"outlier_reset_frames", e.outlier_reset_frames},
                    {"forget_after_s", e.forget_after_s},
                    {"use_images", e.use_images},
                    {"inconsistent_marker_m", e.inconsistent_marker_m},
                    {"image_fit",
                     {{"centroid_std_px", e.image_fit.centroid_std_px},
                      {"axis_std_floor_rad", e.image_fit.axis_std_floor_rad},
                      {"min_axis_length_px", e.image_fit.min_axis_length_px},
                      {"outlier_sigma", e.image_fit.outlier_sigma},
                      {"iterations", e.image_fit.iterations},
                      {"wire_samples", e.image_fit.wire_samples},
                      {"wire_band_clearance", e.image_fit.wire_band_clearance},
                      {"wire_search_px", e.image_fit.wire_search_px},
                      {"wire_min_contrast", e.image_fit.wire_min_contrast},
                      {"wire_std_px", e.image_fit.wire_std_px}}}};
  const FrameCheckConfig& f = c.frame_check;
  j["frame_check"] = {{"max_identical_frames", f.max_identical_frames},
                      {"sampled_rows", f.sampled_rows},
                      {"max_stereo_skew_s", f.max_stereo_skew_s}};
  return j;
}

StereoSourceConfig parse_stereo_source_config(ConfigReader& node,
                                              const std::filesystem::path& base_dir) {
  StereoSourceConfig c;
  c.kind = node.string("kind");
  if (c.kind == "video") {
    ConfigReader v = node.object("video");
    c.video.layout = v.choice("layout", {"two_streams", "side_by_side"}, c.video.layout);
    c.video.left = v.string("left");
    c.video.right = c.video.layout == "two_streams" ? v.string("right") : v.string("right", "");
    c.video.max_skew_s = v.number("max_skew_s", c.video.max_skew_s, 0.0, 10.0);
    c.video.width_px = v.integer("width_px", 0, 0, 16384);
    c.video.height_px = v.integer("height_px", 0, 0, 16384);
    v.finish();
  } else if (c.kind == "image_sequence") {
    ConfigReader s = node.object("image_sequence");
    std::filesystem::path dir = s.string("directory");
    c.image_sequence.directory = dir.is_relative() ? base_dir / dir : dir;
    c.image_sequence.left_pattern = s.string("left_pattern", c.image_sequence.left_pattern);
    c.image_sequence.right_pattern = s.string("right_pattern", c.image_sequence.right_pattern);
    c.image_sequence.frame_rate_hz =
        s.number("frame_rate_hz", c.image_sequence.frame_rate_hz, 1e-3, 10000.0);
    c.image_sequence.width_px = s.integer("width_px", 0, 0, 16384);
    c.image_sequence.height_px = s.integer("height_px", 0, 0, 16384);
    s.finish();
  }
  return c;
}

}  // namespace needlepick
