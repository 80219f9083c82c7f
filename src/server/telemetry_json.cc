#include "server/telemetry_json.h"

#include <cmath>
#include <opencv2/imgcodecs.hpp>

namespace needlepick::server {
namespace {

nlohmann::json joints_json(const JointPositions& q) {
  nlohmann::json a = nlohmann::json::array();
  for (int i = 0; i < kPsmJointCount; ++i) a.push_back(std::isfinite(q[i]) ? q[i] : 0.0);
  return a;
}

nlohmann::json finite_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nullptr; }

nlohmann::json px_list(const StereoObservation& o, bool left) {
  nlohmann::json a = nlohmann::json::array();
  for (const StereoMarkerObservation& m : o.markers) {
    const MarkerObservation& e = left ? m.left : m.right;
    if (e.found) {
      a.push_back({e.p_px.x, e.p_px.y});
    } else {
      a.push_back(nullptr);
    }
  }
  return a;
}

std::string state_slug(NeedleTrackState s) { return std::string(needle_track_state_name(s)); }

}  // namespace

nlohmann::json vec_json(const Vector3& v) {
  return {finite_or_null(v.x()), finite_or_null(v.y()), finite_or_null(v.z())};
}

std::string base64(const unsigned char* data, std::size_t size) {
  static constexpr char kTable[] =
      "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((size + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < size; i += 3) {
    const unsigned v = (unsigned{data[i]} << 16) | (unsigned{data[i + 1]} << 8) | data[i + 2];
    out += kTable[(v >> 18) & 63];
    out += kTable[(v >> 12) & 63];
    out += kTable[(v >> 6) & 63];
    out += kTable[v & 63];
  }
  if (i + 1 == size) {
    const unsigned v = unsigned{data[i]} << 16;
    out += kTable[(v >> 18) & 63];
    out += kTable[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == size) {
    const unsigned v = (unsigned{data[i]} << 16) | (unsigned{data[i + 1]} << 8);
    out += kTable[(v >> 18) & 63];
    out += kTable[(v >> 12) & 63];
    out += kTable[(v >> 6) & 63];
    out += '=';
  }
  return out;
}

namespace {
nlohmann::json link_json(const RobotIoCounters& l) {
  return {{"stale_transitions", l.stale_transitions}, {"messages_received", l.messages_received},
          {"messages_rejected", l.messages_rejected}, {"duplicates", l.duplicates},
          {"out_of_order", l.out_of_order},           {"commands_sent", l.commands_sent}};
}
}  // namespace

nlohmann::json robot_json(const TelemetryContext& c, const pipeline::RobotSnapshot& r) {
  nlohmann::json frames = nlohmann::json::array();
  nlohmann::json tip = nullptr;
  if (c.model != nullptr && r.measured.all_finite()) {
    frames.push_back({0.0, 0.0, 0.0});
    for (const Pose& X : c.model->frames(r.measured)) frames.push_back(vec_json(X.translation()));
    const Vector3 t = c.model->forward_tool_tip(r.measured).translation();
    frames.push_back(vec_json(t));
    tip = vec_json(t);
  }
  return {{"operating_state",
           {{"state", std::string(operating_state_name(r.state))},
            {"is_homed", r.is_homed},
            {"is_busy", r.is_busy},
            {"sub_state", std::string(r.sub_state.data())}}},
          {"measured_js", {{"position", joints_json(r.measured)}}},
          {"setpoint_js", {{"position", joints_json(r.setpoint)}}},
          {"jaw",
           {{"position", finite_or_null(r.jaw_measured_rad)},
            {"setpoint", finite_or_null(r.jaw_setpoint_rad)}}},
          {"tool_tip_R_m", tip},
          {"frames_R_m", frames},
          {"stale", r.stale},
          {"link", link_json(r.link)},
          {"io_errors",
           {{"read", r.read_errors}, {"write", r.write_errors}, {"command", r.command_errors}}},
          {"link_problem", r.link_problem[0] == '\0'
                               ? nlohmann::json(nullptr)
                               : nlohmann::json(std::string(r.link_problem.data()))},
          {"joint_control", std::string(control::joint_control_mode_name(r.joint_mode))}};
}

nlohmann::json needle_json(const TelemetryContext& c, const pipeline::PerceptionSnapshot& p) {
  if (!p.valid) return {{"state", "lost"}, {"tracked", false}};
  const PerceptionOutput& o = p.output;
  const bool have_pose = o.needle.state != NeedleTrackState::kLost;
  const Pose X_RN = c.X_RE * o.needle.X_EN;
  nlohmann::json markers = nlohmann::json::array();
  for (const Marker3d& m : o.markers_E) {
    if (m.valid) {
      markers.push_back(vec_json(c.X_RE * m.p_E));
    } else {
      markers.push_back(nullptr);
    }
  }
  nlohmann::json arc = nlohmann::json::array();
  if (have_pose && c.needle != nullptr) {
    for (int i = 0; i <= 16; ++i) arc.push_back(vec_json(X_RN * c.needle->point_N(i / 16.0)));
  }
  nlohmann::json position = nullptr;
  nlohmann::json pose = nullptr;
  if (have_pose) {
    position = vec_json(X_RN.translation());
    pose = to_row_major(X_RN);
  }
  return {{"state", state_slug(o.needle.state)},
          {"tracked", have_pose},
          {"markers_px",
           {{"left", px_list(o.observation, true)}, {"right", px_list(o.observation, false)}}},
          {"markers_R_m", markers},
          {"arc_R_m", arc},
          {"position_m", position},
          {"X_RN", pose},
          {"frame", "R"},
          {"markers_used", o.needle.markers_used},
          {"latency_ms", to_seconds(o.latency) * 1e3},
          {"seq", o.seq}};
}

nlohmann::json task_json(const pipeline::TaskSnapshot& t) {
  const control::TaskTelemetry& m = t.telemetry;
  nlohmann::json grasp = nullptr;
  if (m.plan) grasp = vec_json(m.plan->p_R_grasp_point);
  return {{"state", std::string(control::task_state_name(m.state))},
          {"phase", std::string(control::task_phase_name(m.phase))},
          {"pbvs_error_m", vec_json(m.pbvs_error_R)},
          {"pbvs_error_norm_m", m.pbvs_error_R.norm()},
          {"target_R_m", vec_json(m.target_R)},
          {"tip_R_m", vec_json(m.tip_corrected_R)},
          {"tool_correction_m", vec_json(m.tool_correction_R)},
          {"tool_correction_valid", m.tool_correction_valid},
          {"tool_observations", m.tool_observations},
          {"needle_still", m.needle_still},
          {"grasp_point_R_m", grasp},
          {"grasp_attempts", m.grasp_attempts}};
}

nlohmann::json timing_json(const pipeline::PipelineTiming& t) {
  nlohmann::json threads = nlohmann::json::object();
  for (std::size_t i = 0; i < pipeline::kThreadCount; ++i) {
    const pipeline::TimingStats& s = t.threads[i];
    threads[pipeline::thread_name(static_cast<pipeline::ThreadId>(i))] = {
        {"rate_hz", s.period_mean_s > 0.0 ? 1.0 / s.period_mean_s : 0.0},
        {"period_ms",
         {{"mean", s.period_mean_s * 1e3},
          {"std", s.period_std_s * 1e3},
          {"max", s.period_max_s * 1e3}}},
        {"compute_ms", {{"mean", s.compute_mean_s * 1e3}, {"max", s.compute_max_s * 1e3}}},
        {"wakeup_late_max_ms", s.wakeup_late_max_s * 1e3},
        {"overruns", s.overruns},
        {"iterations", s.iterations}};
  }
  return {{"threads", threads},
          {"queues",
           {{"frames", {{"depth", t.frame_depth}, {"drops", t.frame_drops}}},
            {"tracked", {{"depth", t.tracked_depth}, {"drops", t.tracked_drops}}},
            {"perceived", {{"depth", t.perception_depth}, {"drops", t.perception_drops}}},
            {"events", {{"drops", t.event_drops}}}}},
          {"glass_to_servo_ms",
           {{"median", finite_or_null(t.glass_to_servo_median_s * 1e3)},
            {"p99", finite_or_null(t.glass_to_servo_p99_s * 1e3)},
            {"count", t.glass_to_servo_count}}}};
}

nlohmann::json camera_status_json(const TelemetryContext& c, const pipeline::CameraSnapshot& camera,
                                  const pipeline::FrameChecksSnapshot& checks) {
  return {{"source", c.camera_source},
          {"pairs", camera.pairs},
          {"exhausted", camera.exhausted},
          {"dropped",
           {{"errors", camera.source_errors},
            {"unpaired", camera.unpaired},
            {"out_of_sync", camera.out_of_sync},
            {"bad_frames", camera.bad_frames}}},
          {"last_error", std::string(camera.last_source_error.data())},
          {"skew_ms", camera.last_skew_s * 1e3},
          {"checked", checks.checked},
          {"refused",
           {{"unpaired", checks.refused_unpaired},
            {"frozen", checks.refused_frozen},
            {"out_of_sync", checks.refused_skew},
            {"format", checks.refused_format}}},
          {"repaired", checks.repaired},
          {"last_refusal", std::string(checks.last_refusal.data())}};
}

nlohmann::json status_json(const TelemetryContext& c, const pipeline::RobotSnapshot& robot,
                           const pipeline::PerceptionSnapshot& perception,
                           const pipeline::TaskSnapshot& task,
                           const pipeline::CameraSnapshot& camera,
                           const pipeline::FrameChecksSnapshot& checks) {
  const nlohmann::json r = robot_json(c, robot);
  const nlohmann::json n = needle_json(c, perception);
  const auto member = [&n](const char* key) {
    return n.contains(key) ? n[key] : nlohmann::json(nullptr);
  };
  return {{"task_state", std::string(control::task_state_name(task.telemetry.state))},
          {"phase", std::string(control::task_phase_name(task.telemetry.phase))},
          {"operating_state", r["operating_state"]},
          {"needle",
           {{"tracked", n.value("tracked", false)},
            {"state", n["state"]},
            {"position_m", member("position_m")},
            {"X_RN", member("X_RN")},
            {"seq", member("seq")},
            {"frame", "R"}}},
          {"measured_js", r["measured_js"]},
          {"jaw", {{"position", r["jaw"]["position"]}}},
          {"robot_stale", robot.stale},
          {"robot_link", r["link"]},
          {"robot_link_problem", r["link_problem"]},
          {"backend", c.backend},
          {"camera", camera_status_json(c, camera, checks)}};
}

nlohmann::json scene_json(const TelemetryContext& c,
                          const std::vector<std::array<Vector3, 4>>& planes_R) {
  nlohmann::json planes = nlohmann::json::array();
  for (const auto& p : planes_R) {
    nlohmann::json corners = nlohmann::json::array();
    for (const Vector3& v : p) corners.push_back(vec_json(v));
    planes.push_back({{"corners_m", corners}});
  }
  return {{"planes_R", planes}, {"camera_R_m", vec_json(c.X_RE.translation())}};
}

nlohmann::json camera_json(const pipeline::FrameSnapshot& f, const pipeline::PerceptionSnapshot& p,
                           const pipeline::TaskSnapshot& t) {
  if (f.left.empty() || f.right.empty()) return nlohmann::json::object();
  std::vector<unsigned char> left, right;
  const std::vector<int> params = {cv::IMWRITE_JPEG_QUALITY, 70};
  cv::imencode(".jpg", f.left, left, params);
  cv::imencode(".jpg", f.right, right, params);
  nlohmann::json j = {{"width", f.left.cols},
                      {"height", f.left.rows},
                      {"seq", f.seq},
                      {"left_jpeg", base64(left.data(), left.size())},
                      {"right_jpeg", base64(right.data(), right.size())}};
  if (p.valid) {
    j["markers_px"] = {{"left", px_list(p.output.observation, true)},
                       {"right", px_list(p.output.observation, false)}};
  }
  const ToolMarkerObservation& tool = t.tool;
  if (tool.found) {
    j["tool_px"] = {{"left", {tool.left_px.x, tool.left_px.y}},
                    {"right", {tool.right_px.x, tool.right_px.y}}};
  } else {
    j["tool_px"] = {{"left", nullptr}, {"right", nullptr}};
  }
  return j;
}

}  // namespace needlepick::server
