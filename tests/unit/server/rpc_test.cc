// JSON-RPC decoding (the API's error codes), the depth-limited parser, base64 and the status
// JSON's contract fields.
#include <catch2/catch.hpp>
#include <string>
#include <variant>

#include "server/rpc.h"
#include "server/telemetry_json.h"
#include "support/shipped_config.h"

using namespace needlepick;
using namespace needlepick::server;

namespace {
RpcError error_of(const std::string& text) {
  const auto r = decode_request(text, 32, 65536);
  REQUIRE(std::holds_alternative<RpcError>(r));
  return std::get<RpcError>(r);
}
}  // namespace

TEST_CASE("rpc: valid requests decode", "[server][rpc]") {
  const auto r = decode_request(R"({"jsonrpc":"2.0","id":7,"method":"status"})", 32, 65536);
  REQUIRE(std::holds_alternative<RpcRequest>(r));
  const RpcRequest& q = std::get<RpcRequest>(r);
  CHECK(q.method == "status");
  REQUIRE(q.id.has_value());
  CHECK(*q.id == 7);
  CHECK(q.params.is_object());
  CHECK(q.params.empty());
  const auto n = decode_request(R"({"jsonrpc":"2.0","method":"abort","params":{}})", 32, 65536);
  REQUIRE(std::holds_alternative<RpcRequest>(n));
  CHECK_FALSE(std::get<RpcRequest>(n).id.has_value());  // a notification
  const auto s = decode_request(
      R"({"jsonrpc":"2.0","id":"a","method":"subscribe","params":{"topics":["*"]}})", 32, 65536);
  REQUIRE(std::holds_alternative<RpcRequest>(s));
  CHECK(std::get<RpcRequest>(s).params["topics"][0] == "*");
}

TEST_CASE("rpc: every malformed request gets the contract's code", "[server][rpc]") {
  CHECK(error_of("{").code == kParseError);
  CHECK(error_of("not json").code == kParseError);
  CHECK(error_of("").code == kParseError);
  CHECK(error_of("[]").code == kInvalidRequest);  // batches refused
  CHECK(error_of("42").code == kInvalidRequest);
  CHECK(error_of(R"({"id":1,"method":"status"})").code == kInvalidRequest);  // no jsonrpc
  CHECK(error_of(R"({"jsonrpc":"1.0","id":1,"method":"status"})").code == kInvalidRequest);
  CHECK(error_of(R"({"jsonrpc":"2.0","id":1})").code == kInvalidRequest);
  CHECK(error_of(R"({"jsonrpc":"2.0","id":1,"method":5})").code == kInvalidRequest);
  CHECK(error_of(R"({"jsonrpc":"2.0","id":{},"method":"x"})").code == kInvalidRequest);
  CHECK(error_of(R"({"jsonrpc":"2.0","id":1,"method":"x","extra":1})").code == kInvalidRequest);
  const RpcError p = error_of(R"({"jsonrpc":"2.0","id":3,"method":"x","params":[1]})");
  CHECK(p.code == kInvalidParams);
  CHECK(p.id == 3);  // the id is echoed when it could be read
  // Too large and too deep.
  const std::string big = R"({"jsonrpc":"2.0","id":1,"method":")" + std::string(70000, 'a') + "\"}";
  CHECK(error_of(big).code == kInvalidRequest);
  std::string deep;
  for (int i = 0; i < 100; ++i) deep += "[";
  for (int i = 0; i < 100; ++i) deep += "]";
  const RpcError d = error_of(deep);
  CHECK(d.code == kParseError);
  CHECK(d.message.find("deeper") != std::string::npos);
  std::string ok_depth;
  for (int i = 0; i < 10; ++i) ok_depth += "[";
  for (int i = 0; i < 10; ++i) ok_depth += "]";
  std::string why;
  CHECK(parse_limited(ok_depth, 32, why).has_value());
}

TEST_CASE("rpc: a parse error over invalid UTF-8 still serialises", "[server][rpc]") {
  // Found while writing the rpc_request fuzz target, whose invariant it breaks (its corpus
  // replays it: regression_invalid_utf8_parse_error): the parser's message quoted the bad byte,
  // and dump() of the error response threw inside the HTTP handler of POST /api/rpc, out of
  // the server's io loop.
  const RpcError e = error_of("{\"jsonrpc\":\"2.0\",\"id\":1,\"method\":\xff}");
  CHECK(e.code == kParseError);
  CHECK_NOTHROW(rpc_error(e.id, e.code, e.message).dump());
  for (const char c : e.message) CHECK((c >= 0x20 && c < 0x7f));
  // A long bad token is not echoed whole.
  CHECK(error_of("\"" + std::string(5000, 'a')).message.size() < 400);
}

TEST_CASE("rpc: responses and notifications have the 2.0 envelope", "[server][rpc]") {
  const nlohmann::json r = rpc_result(1, {{"a", 1}});
  CHECK(r["jsonrpc"] == "2.0");
  CHECK(r["id"] == 1);
  CHECK(r["result"]["a"] == 1);
  const nlohmann::json e = rpc_error(nullptr, kUnauthorized, "no");
  CHECK(e["error"]["code"] == -32001);
  CHECK(e["id"].is_null());
  const nlohmann::json n = rpc_notification("telemetry", {{"topic", "robot"}});
  CHECK(n["method"] == "telemetry");
  CHECK_FALSE(n.contains("id"));
  CHECK(rpc_code_for(Status(StatusCode::kFailedPrecondition, "")) == kNotAllowed);
  CHECK(rpc_code_for(Status(StatusCode::kUnsafe, "")) == kRefusedForSafety);
}

TEST_CASE("base64 matches RFC 4648 test vectors", "[server]") {
  auto b64 = [](const std::string& s) {
    return base64(reinterpret_cast<const unsigned char*>(s.data()), s.size());
  };
  CHECK(b64("") == "");
  CHECK(b64("f") == "Zg==");
  CHECK(b64("fo") == "Zm8=");
  CHECK(b64("foo") == "Zm9v");
  CHECK(b64("foob") == "Zm9vYg==");
  CHECK(b64("fooba") == "Zm9vYmE=");
  CHECK(b64("foobar") == "Zm9vYmFy");
}

TEST_CASE("status JSON carries the contract's fields", "[server]") {
  const PsmModel model(load_psm_kinematics(default_psm_kinematics_path(shipped_config_dir())));
  const NeedleModel needle;
  TelemetryContext c;
  c.model = &model;
  c.needle = &needle;
  c.backend = "sim";
  pipeline::RobotSnapshot r;
  r.state = OperatingState::kEnabled;
  r.is_homed = true;
  r.measured = JointPositions{0.0, 0.0, 0.1, 0.0, 0.0, 0.0};
  r.stale = false;
  pipeline::PerceptionSnapshot p;
  pipeline::TaskSnapshot t;
  const nlohmann::json s = status_json(c, r, p, t);
  CHECK(s["task_state"] == "IDLE");
  CHECK(s["operating_state"]["state"] == "ENABLED");
  CHECK(s["operating_state"]["is_homed"] == true);
  CHECK(s["operating_state"]["is_busy"] == false);
  CHECK(s["needle"]["tracked"] == false);
  CHECK(s["needle"].contains("position_m"));
  CHECK(s["measured_js"]["position"].size() == 6);
  CHECK(s["jaw"].contains("position"));
  // NaN never reaches JSON.
  r.jaw_measured_rad = std::nan("");
  CHECK(status_json(c, r, p, t)["jaw"]["position"].is_null());
}

TEST_CASE("status JSON reports the needle pose in R through X_RE", "[server]") {
  const NeedleModel needle;
  TelemetryContext c;
  c.needle = &needle;
  c.backend = "sim";
  c.X_RE = Pose(Eigen::Translation3d(0.01, -0.02, -0.15) *
                Eigen::AngleAxisd(0.7, Vector3(1.0, 2.0, 3.0).normalized()));
  pipeline::RobotSnapshot r;
  pipeline::PerceptionSnapshot p;
  p.valid = true;
  p.output.seq = 41;
  p.output.needle.state = NeedleTrackState::kTracked;
  p.output.needle.X_EN =
      Pose(Eigen::Translation3d(0.003, 0.001, 0.08) * Eigen::AngleAxisd(2.0, Vector3::UnitY()));
  pipeline::TaskSnapshot t;
  const nlohmann::json n = status_json(c, r, p, t)["needle"];
  CHECK(n["tracked"] == true);
  CHECK(n["state"] == "tracked");
  CHECK(n["seq"] == 41);
  CHECK(n["frame"] == "R");
  const Pose X_RN = c.X_RE * p.output.needle.X_EN;
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) {
      CHECK(n["X_RN"][i][j].get<double>() == Approx(X_RN.matrix()(i, j)).margin(1e-15));
    }
  }
  CHECK(n["position_m"][2].get<double>() == Approx(X_RN.translation().z()).margin(1e-15));
  p.output.needle.state = NeedleTrackState::kLost;
  const nlohmann::json lost = status_json(c, r, p, t)["needle"];
  CHECK(lost["tracked"] == false);
  CHECK(lost["state"] == "lost");
  CHECK(lost["X_RN"].is_null());
  CHECK(lost["position_m"].is_null());
}
