// The sawSocketStreamer datagram codec: round trips of every item and command, the dVRK's own
// output shapes, and hostile input (truncated, oversized, deep, non-finite, wrong lengths and
// types, non-orthonormal rotations) rejected without throwing.
#include "robot_io/crtk_json.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <random>
#include <string>
#include <vector>

namespace needlepick::crtk_json {
namespace {

using Catch::Matchers::Contains;

JointPositions random_joints(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  return JointPositions{u(rng), u(rng), u(rng), u(rng), u(rng), u(rng)};
}

Pose random_pose(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Pose X = Pose::Identity();
  X.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
  X.translation() = Vector3(u(rng), u(rng), u(rng)) * 0.2;
  return X;
}

template <typename T>
T decoded_as(const Result<RobotItem>& r) {
  INFO(r.status().message());
  REQUIRE(r.is_ok());
  REQUIRE(std::holds_alternative<T>(*r));
  return std::get<T>(*r);
}

std::string encoded(const RobotItem& item) {
  const Result<std::string> r = encode_robot_item(item);
  REQUIRE(r.is_ok());
  CHECK(r->size() <= kMaxDatagramBytes);
  return *r;
}

std::string encoded(const CommandItem& command) {
  const Result<std::string> r = encode_command(command);
  REQUIRE(r.is_ok());
  CHECK(r->size() <= kMaxDatagramBytes);
  return *r;
}

// A measured_js datagram as the tests below mutate it.
const std::string kValidJs =
    R"({"measured_js":{"Name":["a","b","c","d","e","f"],"Position":[0.1,0.2,0.05,0.3,0.4,0.5],)"
    R"("Velocity":[0,0,0,0,0,0],"Effort":[0,0,0,0,0,0],"Timestamp":1.5,"Valid":true}})";
const std::string kValidCp = R"({"measured_cp":{"Position":{"Rotation":[[1,0,0],[0,1,0],[0,0,1]],)"
                             R"("Translation":[0.01,0.02,-0.1]},"Timestamp":1.5,"Valid":true}})";

}  // namespace

TEST_CASE("joint state items round trip exactly", "[crtk_json]") {
  std::mt19937_64 rng(GENERATE(1u, 2u, 3u, 4u));
  const StateKind kind = GENERATE(StateKind::kMeasured, StateKind::kSetpoint);
  JointStateItem item;
  item.kind = kind;
  item.value.position = random_joints(rng);
  item.value.velocity = JointVelocities(random_joints(rng).vector());
  item.value.effort = JointEfforts(random_joints(rng).vector());
  item.value.stamp = Timestamp{19'699'493'094};
  item.value.valid = (rng() % 2) == 0;

  const std::string datagram = encoded(item);
  CHECK_THAT(datagram,
             Contains(kind == StateKind::kMeasured ? "\"measured_js\"" : "\"setpoint_js\""));
  CHECK_THAT(datagram, Contains("\"AutomaticTimestamp\":true"));
  CHECK_THAT(datagram,
             Contains(R"("Name":["yaw","pitch","insertion","roll","wrist_pitch","wrist_yaw"])"));
  const auto back = decoded_as<JointStateItem>(decode_robot_item(datagram));
  CHECK(back.kind == kind);
  CHECK(back.value.position == item.value.position);
  CHECK(back.value.velocity == item.value.velocity);
  CHECK(back.value.effort == item.value.effort);
  CHECK(back.value.stamp == item.value.stamp);
  CHECK(back.value.valid == item.value.valid);
}

TEST_CASE("Cartesian items round trip exactly", "[crtk_json]") {
  std::mt19937_64 rng(GENERATE(5u, 6u, 7u));
  const StateKind kind = GENERATE(StateKind::kMeasured, StateKind::kSetpoint);
  const bool local = GENERATE(true, false);
  CartesianItem item;
  item.kind = kind;
  item.local = local;
  item.value.X_RK = random_pose(rng);
  item.value.stamp = Timestamp{3'600'000'000'123};
  item.value.valid = true;

  const std::string datagram = encoded(item);
  const std::string name = kind == StateKind::kMeasured ? "measured_cp" : "setpoint_cp";
  CHECK_THAT(datagram, Contains("{\"" + std::string(local ? "local/" : "") + name + "\""));
  const auto back = decoded_as<CartesianItem>(decode_robot_item(datagram));
  CHECK(back.kind == kind);
  CHECK(back.local == local);
  CHECK(back.value.X_RK.matrix() == item.value.X_RK.matrix());
  CHECK(back.value.stamp == item.value.stamp);
  CHECK(back.value.valid);
}

TEST_CASE("jaw and operating_state items round trip exactly", "[crtk_json]") {
  SECTION("jaw") {
    const StateKind kind = GENERATE(StateKind::kMeasured, StateKind::kSetpoint);
    JawItem item;
    item.kind = kind;
    item.value = JawState{0.7123456789, -0.25, 0.0125, Timestamp{42'000'000}, true};
    const std::string datagram = encoded(item);
    CHECK_THAT(datagram,
               Contains(kind == StateKind::kMeasured ? "jaw/measured_js" : "jaw/setpoint_js"));
    const auto back = decoded_as<JawItem>(decode_robot_item(datagram));
    CHECK(back.kind == kind);
    CHECK(back.value.position_rad == item.value.position_rad);
    CHECK(back.value.velocity_rad_s == item.value.velocity_rad_s);
    CHECK(back.value.effort_nm == item.value.effort_nm);
    CHECK(back.value.stamp == item.value.stamp);
  }
  SECTION("operating_state") {
    const OperatingState state = GENERATE(OperatingState::kDisabled, OperatingState::kEnabled,
                                          OperatingState::kPaused, OperatingState::kFault);
    OperatingStateItem item;
    item.value = OperatingStateReport{state, true, false, "tracking error on \"outer_pitch\""};
    const bool with_stamp = GENERATE(true, false);
    if (with_stamp) item.stamp = Timestamp{1'250'000'000};
    const std::string datagram = encoded(item);
    CHECK_THAT(datagram,
               Contains("\"State\":\"" + std::string(operating_state_name(state)) + "\""));
    const auto back = decoded_as<OperatingStateItem>(decode_robot_item(datagram));
    CHECK(back.value.state == state);
    CHECK(back.value.is_homed);
    CHECK_FALSE(back.value.is_busy);
    CHECK(back.value.sub_state == item.value.sub_state);
    CHECK(back.stamp == item.stamp);
  }
}

TEST_CASE("commands round trip exactly", "[crtk_json]") {
  std::mt19937_64 rng(11);
  const JointPositions q = random_joints(rng);
  SECTION("servo_jp") {
    const std::string d = encoded(CommandItem{ServoJp{q}});
    CHECK_THAT(d, Contains("{\"servo_jp\":{\"Goal\":["));
    const Result<CommandItem> back = decode_command(d);
    REQUIRE(back.is_ok());
    REQUIRE(std::holds_alternative<ServoJp>(*back));
    CHECK(std::get<ServoJp>(*back).goal == q);
  }
  SECTION("move_jp") {
    const Result<CommandItem> back = decode_command(encoded(CommandItem{MoveJp{q}}));
    REQUIRE(back.is_ok());
    REQUIRE(std::holds_alternative<MoveJp>(*back));
    CHECK(std::get<MoveJp>(*back).goal == q);
  }
  SECTION("jaw/servo_jp") {
    const std::string d = encoded(CommandItem{JawServoJp{0.61}});
    CHECK(d == R"({"jaw/servo_jp":{"Goal":[0.61]}})");
    const Result<CommandItem> back = decode_command(d);
    REQUIRE(back.is_ok());
    REQUIRE(std::holds_alternative<JawServoJp>(*back));
    CHECK(std::get<JawServoJp>(*back).goal_rad == 0.61);
  }
  SECTION("hold") {
    const std::string d = encoded(CommandItem{Hold{}});
    CHECK(d == R"({"hold":""})");
    const Result<CommandItem> back = decode_command(d);
    REQUIRE(back.is_ok());
    CHECK(std::holds_alternative<Hold>(*back));
    CHECK(decode_command(R"({"hold":null})").is_ok());
    CHECK(decode_command(R"({"hold":{}})").is_ok());
  }
  SECTION("state_command") {
    const StateCommand c =
        GENERATE(StateCommand::kEnable, StateCommand::kDisable, StateCommand::kHome,
                 StateCommand::kUnhome, StateCommand::kPause, StateCommand::kResume);
    const std::string d = encoded(CommandItem{StateCommandItem{c}});
    CHECK(d == "{\"state_command\":\"" + std::string(state_command_name(c)) + "\"}");
    const Result<CommandItem> back = decode_command(d);
    REQUIRE(back.is_ok());
    REQUIRE(std::holds_alternative<StateCommandItem>(*back));
    CHECK(std::get<StateCommandItem>(*back).command == c);
  }
}

TEST_CASE("the longest items stay below the sawSocketStreamer buffer", "[crtk_json]") {
  // 17 significant digits and a three-digit exponent: the widest a double prints.
  const double wide = -1.2345678901234567e-300;
  JointStateItem js;
  js.value.position = JointPositions(Vector6::Constant(wide));
  js.value.velocity = JointVelocities(Vector6::Constant(wide));
  js.value.effort = JointEfforts(Vector6::Constant(wide));
  js.value.stamp = Timestamp{999'999'999'123'456'789};
  const std::string d = encoded(js);
  INFO(d.size() << " bytes");
  CHECK(d.size() < 1023);
  CHECK(decode_robot_item(d).is_ok());

  CartesianItem cp;
  cp.value.X_RK.translation() = Vector3::Constant(wide);
  cp.value.stamp = js.value.stamp;
  CHECK(encoded(cp).size() < 1023);
}

TEST_CASE("encoders refuse non-finite values", "[crtk_json]") {
  JointStateItem js;
  js.value.position[2] = std::nan("");
  CHECK_FALSE(encode_robot_item(js).is_ok());
  CartesianItem cp;
  cp.value.X_RK.translation().x() = INFINITY;
  CHECK_FALSE(encode_robot_item(cp).is_ok());
  JointPositions q;
  q[0] = std::nan("");
  CHECK_FALSE(encode_command(ServoJp{q}).is_ok());
  CHECK_FALSE(encode_command(MoveJp{q}).is_ok());
  CHECK_FALSE(encode_command(JawServoJp{INFINITY}).is_ok());
}

TEST_CASE("items shaped as the dVRK sends them decode", "[crtk_json]") {
  // Field order, null Velocity/Effort and the extra frame names follow sawSocketStreamer output.
  const std::string js = R"({"measured_js":{"AutomaticTimestamp":true,"Effort":null,)"
                         R"("Name":["outer_yaw","outer_pitch","outer_insertion","outer_roll",)"
                         R"("outer_wrist_pitch","outer_wrist_yaw"],)"
                         R"("Position":[0.1,-0.2,0.12,0,0.3,-0.3],"Timestamp":19.699493094000001,)"
                         R"("Valid":true,"Velocity":null}})";
  const auto j = decoded_as<JointStateItem>(decode_robot_item(js));
  CHECK(j.value.position[2] == 0.12);
  CHECK(j.value.velocity.vector().isZero());
  CHECK(j.value.effort.vector().isZero());
  CHECK(j.value.stamp == Timestamp{19'699'493'094});

  const std::string cp =
      R"({"setpoint_cp":{"AutomaticTimestamp":false,"MovingFrame":"PSM1","Position":{"Rotation":)"
      R"([[3.6732051033050439e-06,0.99999999996626898,7.3464102066435871e-06],)"
      R"([0.99999999996626898,-3.6732051033050439e-06,0],)"
      R"([2.6984713036542945e-11,7.3464102066435871e-06,-0.99999999997301503]],)"
      R"("Translation":[0.001,0.002,-0.1]},"ReferenceFrame":"PSM1_base","Timestamp":20.5,)"
      R"("Valid":true}})";
  const auto c = decoded_as<CartesianItem>(decode_robot_item(cp));
  CHECK(c.kind == StateKind::kSetpoint);
  CHECK(c.value.X_RK.translation().z() == -0.1);

  const std::string op =
      R"({"operating_state":{"State":"ENABLED","IsHomed":true,"IsBusy":false,"SubState":""}})";
  const auto o = decoded_as<OperatingStateItem>(decode_robot_item(op));
  CHECK(o.value.state == OperatingState::kEnabled);
  CHECK_FALSE(o.stamp.has_value());

  const std::string jaw =
      R"({"jaw/measured_js":{"Name":["jaw"],"Position":[0.5],"Velocity":[],"Effort":[],)"
      R"("Timestamp":2,"Valid":true}})";
  CHECK(decoded_as<JawItem>(decode_robot_item(jaw)).value.position_rad == 0.5);
}

TEST_CASE("brackets and quotes inside strings do not count as nesting", "[crtk_json]") {
  const std::string names = R"(["[[[[[[[[[[","{{{{{{{{{{","a\"[[[[[[[[[[","]]]]","}}}}","\\"])";
  const std::string d = R"({"measured_js":{"Name":)" + names +
                        R"(,"Position":[0,0,0,0,0,0],"Timestamp":1,"Valid":true}})";
  CHECK(decode_robot_item(d).is_ok());
}

TEST_CASE("hostile robot datagrams are rejected without throwing", "[crtk_json][hostile]") {
  const std::string pos6 = R"("Position":[0.1,0.2,0.05,0.3,0.4,0.5])";
  const std::string tail = R"("Timestamp":1.5,"Valid":true)";
  const auto js = [&](const std::string& body) { return R"({"measured_js":{)" + body + "}}"; };
  const auto cp = [&](const std::string& rotation, const std::string& translation = "[0,0,0]") {
    return R"({"measured_cp":{"Position":{"Rotation":)" + rotation + R"(,"Translation":)" +
           translation + "}," + tail + "}}";
  };
  const std::string identity = "[[1,0,0],[0,1,0],[0,0,1]]";

  const std::vector<std::pair<std::string, std::string>> cases = {
      {"empty", ""},
      {"whitespace", "   "},
      {"not JSON", "hello dVRK"},
      {"top-level array", R"([{"measured_js":{}}])"},
      {"top-level number", "42"},
      {"top-level string", R"("measured_js")"},
      {"two items in one datagram", R"({"measured_js":{},"measured_cp":{}})"},
      {"empty object", "{}"},
      {"unknown item", R"({"measured_xx":{}})"},
      {"payload not an object", R"({"measured_js":[1,2,3]})"},
      {"missing Position", js(tail)},
      {"missing Timestamp", js(pos6 + R"(,"Valid":true)")},
      {"missing Valid", js(pos6 + R"(,"Timestamp":1.5)")},
      {"17 positions", js(R"("Position":[0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0],)" + tail)},
      {"velocity of another length", js(R"("Position":[0,0,0,0,0,0],"Velocity":[0,0],)" + tail)},
      {"5 velocities", js(pos6 + R"(,"Velocity":[0,0,0,0,0],)" + tail)},
      {"7 efforts", js(pos6 + R"(,"Effort":[0,0,0,0,0,0,0],)" + tail)},
      {"5 names", js(R"("Name":["a","b","c","d","e"],)" + pos6 + "," + tail)},
      {"names not strings", js(R"("Name":[1,2,3,4,5,6],)" + pos6 + "," + tail)},
      {"position as string", js(R"("Position":"0.1,0.2",)" + tail)},
      {"position element as string", js(R"("Position":[0.1,"0.2",0,0,0,0],)" + tail)},
      {"position element bool", js(R"("Position":[0.1,true,0,0,0,0],)" + tail)},
      {"position element null", js(R"("Position":[0.1,null,0,0,0,0],)" + tail)},
      {"position element nested", js(R"("Position":[0.1,[0.2],0,0,0,0],)" + tail)},
      {"overflow 1e999", js(R"("Position":[0.1,1e999,0,0,0,0],)" + tail)},
      {"overflow -1e999", js(R"("Position":[0.1,-1e999,0,0,0,0],)" + tail)},
      {"overflow in velocity", js(pos6 + R"(,"Velocity":[0,0,0,0,0,1e400],)" + tail)},
      {"NaN literal", js(R"("Position":[NaN,0,0,0,0,0],)" + tail)},
      {"Infinity literal", js(R"("Position":[Infinity,0,0,0,0,0],)" + tail)},
      {"timestamp as string", js(pos6 + R"(,"Timestamp":"1.5","Valid":true)")},
      {"timestamp negative", js(pos6 + R"(,"Timestamp":-1,"Valid":true)")},
      {"timestamp huge", js(pos6 + R"(,"Timestamp":1e300,"Valid":true)")},
      {"timestamp overflow", js(pos6 + R"(,"Timestamp":1e999,"Valid":true)")},
      {"valid as number", js(pos6 + R"(,"Timestamp":1.5,"Valid":1)")},
      {"jaw with 2 positions",
       R"({"jaw/measured_js":{"Position":[0.1,0.2],"Timestamp":1,"Valid":true}})"},
      {"rotation 2 rows", cp("[[1,0,0],[0,1,0]]")},
      {"rotation row of 4", cp("[[1,0,0,0],[0,1,0],[0,0,1]]")},
      {"rotation flat", cp("[1,0,0,0,1,0,0,0,1]")},
      {"rotation scaled", cp("[[1.01,0,0],[0,1.01,0],[0,0,1.01]]")},
      {"rotation reflection", cp("[[1,0,0],[0,1,0],[0,0,-1]]")},
      {"rotation shear", cp("[[1,0.1,0],[0,1,0],[0,0,1]]")},
      {"rotation zero", cp("[[0,0,0],[0,0,0],[0,0,0]]")},
      {"rotation overflow", cp("[[1e999,0,0],[0,1,0],[0,0,1]]")},
      {"translation of 2", cp(identity, "[0,0]")},
      {"translation string", cp(identity, R"(["0",0,0])")},
      {"position not object", R"({"measured_cp":{"Position":[1,2,3],)" + tail + "}}"},
      {"state unknown", R"({"operating_state":{"State":"READY","IsHomed":true,"IsBusy":false}})"},
      {"state as number", R"({"operating_state":{"State":3,"IsHomed":true,"IsBusy":false}})"},
      {"is_homed string",
       R"({"operating_state":{"State":"ENABLED","IsHomed":"true","IsBusy":false}})"},
      {"missing IsBusy", R"({"operating_state":{"State":"ENABLED","IsHomed":true}})"},
      {"sub_state number",
       R"({"operating_state":{"State":"FAULT","IsHomed":false,"IsBusy":false,"SubState":7}})"},
      {"invalid UTF-8", std::string(R"({"operating_state":{"State":"EN)") + "\xff\xfe" +
                            R"(","IsHomed":true,"IsBusy":false}})"},
      {"embedded NUL", std::string(R"({"measured_js":)") + std::string(1, '\0') + "{}}"},
      {"trailing garbage", kValidJs + "x"},
      {"two concatenated items", kValidJs + kValidJs},
      {"comment", R"({"measured_js":/* hi */{}})"},
  };
  for (const auto& [what, datagram] : cases) {
    INFO(what << ": " << datagram);
    Result<RobotItem> r = Status{};
    REQUIRE_NOTHROW(r = decode_robot_item(datagram));
    CHECK_FALSE(r.is_ok());
    CHECK(r.status().code() == StatusCode::kInvalidArgument);
    CHECK_FALSE(r.status().message().empty());
  }
}

TEST_CASE("joint states of other tools decode with their count and are not valid", "[crtk_json]") {
  // dVRK 2.x before the tool is engaged: the 7 controller joints.
  const Result<RobotItem> seven = decode_robot_item(
      R"({"measured_js":{"Name":["yaw","pitch","insertion","disc_1","disc_2","disc_3","disc_4"],)"
      R"("Position":[0,0,0.1,0,0,0,0],"Velocity":null,"Effort":null,"Timestamp":1.5,"Valid":true}})"
      "\n");
  REQUIRE(seven.is_ok());
  const auto& js7 = std::get<JointStateItem>(*seven);
  CHECK(js7.joint_count == 7);
  CHECK_FALSE(js7.names_known);
  CHECK_FALSE(js7.value.valid);
  CHECK(js7.value.position == JointPositions{});
  // Six joints of the 2.x PSM, upstream's own shape (keys sorted, trailing newline).
  const Result<RobotItem> six = decode_robot_item(
      R"({"measured_js":{"AutomaticTimestamp":true,"Effort":null,"Name":["yaw","pitch",)"
      R"("insertion","roll","wrist_pitch","wrist_yaw"],"Position":[0.1,0,0.1,0,0,0],)"
      R"("Timestamp":19.69,"Valid":true,"Velocity":null}})"
      "\n");
  REQUIRE(six.is_ok());
  const auto& js6 = std::get<JointStateItem>(*six);
  CHECK(js6.joint_count == 6);
  CHECK(js6.names_known);
  CHECK(js6.value.valid);
  CHECK(js6.value.position[0] == 0.1);
  // dVRK 2.0–2.2 names: the same six joints.
  const Result<RobotItem> old = decode_robot_item(
      R"({"measured_js":{"Name":["outer_yaw","outer_pitch","outer_insertion","outer_roll",)"
      R"("outer_wrist_pitch","outer_wrist_yaw"],"Position":[0,0,0.1,0,0,0],"Timestamp":1,)"
      R"("Valid":true}})");
  REQUIRE(old.is_ok());
  CHECK(std::get<JointStateItem>(*old).names_known);
  // Other names: not a tool we drive.
  const Result<RobotItem> other = decode_robot_item(
      R"({"measured_js":{"Name":["a","b","c","d","e","f"],"Position":[0,0,0.1,0,0,0],)"
      R"("Timestamp":1,"Valid":true}})");
  REQUIRE(other.is_ok());
  CHECK_FALSE(std::get<JointStateItem>(*other).names_known);
  // An arm never powered since the dVRK started: null vectors, present but not ready.
  for (const char* d :
       {R"({"measured_js":{"AutomaticTimestamp":true,"Effort":null,"Name":null,"Position":null,)"
        R"("Timestamp":0,"Valid":false,"Velocity":null}})",
        R"({"measured_js":{"Position":[],"Timestamp":1.5,"Valid":true}})"}) {
    INFO(d);
    const Result<RobotItem> cold = decode_robot_item(d);
    REQUIRE(cold.is_ok());
    CHECK(std::get<JointStateItem>(*cold).joint_count == 0);
    CHECK_FALSE(std::get<JointStateItem>(*cold).value.valid);
  }
  const Result<RobotItem> no_jaw = decode_robot_item(
      R"({"jaw/setpoint_js":{"Effort":null,"Name":null,"Position":null,"Timestamp":0,)"
      R"("Valid":false,"Velocity":null}})");
  REQUIRE(no_jaw.is_ok());
  CHECK_FALSE(std::get<JawItem>(*no_jaw).value.valid);
  // UNDEFINED and an unstamped event.
  const Result<RobotItem> op = decode_robot_item(
      R"({"operating_state":{"AutomaticTimestamp":true,"IsBusy":false,"IsHomed":false,)"
      R"("State":"UNDEFINED","SubState":"","Timestamp":0,"Valid":true}})");
  REQUIRE(op.is_ok());
  CHECK(std::get<OperatingStateItem>(*op).value.state == OperatingState::kUndefined);
  CHECK_FALSE(std::get<OperatingStateItem>(*op).stamp.has_value());
}

TEST_CASE("void commands ignore their payload, system commands and item names decode",
          "[crtk_json]") {
  for (const char* d :
       {R"({"hold":""})", R"({"hold":"now"})", R"({"hold":1})", R"({"hold":null})"}) {
    INFO(d);
    const Result<CommandItem> c = decode_command(d);
    REQUIRE(c.is_ok());
    CHECK(std::holds_alternative<Hold>(*c));
  }
  const Result<CommandItem> home = decode_command(R"({"home":""})");
  REQUIRE(home.is_ok());
  CHECK(std::get<SystemCommand>(*home).kind == SystemCommand::Kind::kHome);
  CHECK(*encode_command(SystemCommand{SystemCommand::Kind::kPowerOn}) == R"({"power_on":""})");
  CHECK(*encode_command(SystemCommand{SystemCommand::Kind::kPowerOff}) == R"({"power_off":""})");
  CHECK(*decode_item_name("{\"calibration_mode\":null}\n") == "calibration_mode");
  CHECK_FALSE(decode_item_name(R"({"a":1,"b":2})").is_ok());
  CHECK_FALSE(decode_item_name("[]").is_ok());
}

TEST_CASE("every truncation of a valid datagram is rejected", "[crtk_json][hostile]") {
  const std::string full = GENERATE(kValidJs, kValidCp);
  REQUIRE(decode_robot_item(full).is_ok());
  for (std::size_t n = 0; n < full.size(); ++n) {
    INFO(full.substr(0, n));
    CHECK_FALSE(decode_robot_item(std::string_view(full).substr(0, n)).is_ok());
  }
}

TEST_CASE("size and depth caps", "[crtk_json][hostile]") {
  SECTION("padded to the cap is accepted, one byte more is not") {
    std::string d = kValidJs;
    d.insert(1, kMaxDatagramBytes - d.size(), ' ');
    REQUIRE(d.size() == kMaxDatagramBytes);
    CHECK(decode_robot_item(d).is_ok());
    d.insert(1, 1, ' ');  // insert(pos, const char*) trips GCC 12's -Wrestrict at -O3
    REQUIRE(d.size() == 1023);
    const Result<RobotItem> r = decode_robot_item(d);
    CHECK_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Contains("exceeds"));
  }
  SECTION("oversized command") {
    std::string d = R"({"hold":""})";
    d.append(5000, ' ');
    CHECK_FALSE(decode_command(d).is_ok());
  }
  SECTION("deep nesting") {
    const int depth = GENERATE(kMaxJsonDepth + 1, 400, 100000);
    std::string d(static_cast<std::size_t>(depth), '[');
    d.append(static_cast<std::size_t>(depth), ']');
    Result<RobotItem> r = Status{};
    REQUIRE_NOTHROW(r = decode_robot_item(d));
    CHECK_FALSE(r.is_ok());
    CHECK_FALSE(decode_command(d).is_ok());
  }
  SECTION("deep nesting inside an otherwise valid item") {
    const std::string deep = std::string(8, '[') + std::string(8, ']');
    const std::string d = R"({"measured_js":{"Extra":)" + deep +
                          R"(,"Position":[0,0,0,0,0,0],"Timestamp":1,"Valid":true}})";
    const Result<RobotItem> r = decode_robot_item(d);
    CHECK_FALSE(r.is_ok());
    CHECK_THAT(r.status().message(), Contains("nested"));
  }
}

TEST_CASE("hostile command datagrams are rejected without throwing", "[crtk_json][hostile]") {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"empty", ""},
      {"not JSON", "servo_jp 0 0 0 0 0 0"},
      {"unknown command", R"({"servo_cp":{"Goal":[0,0,0,0,0,0]}})"},
      {"two commands", R"({"hold":"","state_command":"enable"})"},
      {"servo 5 goals", R"({"servo_jp":{"Goal":[0,0,0,0,0]}})"},
      {"servo 7 goals", R"({"servo_jp":{"Goal":[0,0,0,0,0,0,0]}})"},
      {"servo no goal", R"({"servo_jp":{}})"},
      {"servo goal string", R"({"servo_jp":{"Goal":"0,0,0,0,0,0"}})"},
      {"servo goal element string", R"({"servo_jp":{"Goal":[0,"0",0,0,0,0]}})"},
      {"servo goal overflow", R"({"servo_jp":{"Goal":[0,0,1e999,0,0,0]}})"},
      {"servo payload array", R"({"servo_jp":[0,0,0,0,0,0]})"},
      {"move 5 goals", R"({"move_jp":{"Goal":[0,0,0,0,0]}})"},
      {"move overflow", R"({"move_jp":{"Goal":[-1e999,0,0,0,0,0]}})"},
      {"jaw 2 goals", R"({"jaw/servo_jp":{"Goal":[0.1,0.2]}})"},
      {"jaw empty goal", R"({"jaw/servo_jp":{"Goal":[]}})"},
      {"jaw goal scalar", R"({"jaw/servo_jp":{"Goal":0.1}})"},
      {"jaw overflow", R"({"jaw/servo_jp":{"Goal":[1e999]}})"},
      {"state command unknown", R"({"state_command":"explode"})"},
      {"state command upper case", R"({"state_command":"ENABLE"})"},
      {"state command number", R"({"state_command":1})"},
      {"state command object", R"({"state_command":{"command":"enable"}})"},
  };
  for (const auto& [what, datagram] : cases) {
    INFO(what << ": " << datagram);
    Result<CommandItem> r = Status{};
    REQUIRE_NOTHROW(r = decode_command(datagram));
    CHECK_FALSE(r.is_ok());
  }
}

TEST_CASE("random mutations never throw and never yield invalid values", "[crtk_json][hostile]") {
  // A small in-test fuzzer until the fuzz target exists: flip, insert and delete bytes of valid
  // datagrams; whatever decodes must be complete and finite.
  std::mt19937_64 rng(20240611);
  const std::vector<std::string> seeds = {
      kValidJs,
      kValidCp,
      R"({"operating_state":{"State":"ENABLED","IsHomed":true,"IsBusy":false,"SubState":""}})",
      R"({"servo_jp":{"Goal":[0.1,0.2,0.05,0.3,0.4,0.5]}})",
      R"({"state_command":"enable"})",
      R"({"jaw/servo_jp":{"Goal":[0.5]}})"};
  const std::string alphabet = "{}[]\",:0123456789.eE+-truefalsn \\/\x01\xff";
  int accepted = 0;
  for (int i = 0; i < 20000; ++i) {
    std::string d = seeds[rng() % seeds.size()];
    const int edits = 1 + static_cast<int>(rng() % 4);
    for (int e = 0; e < edits && !d.empty(); ++e) {
      const std::size_t at = rng() % d.size();
      const char c = alphabet[rng() % alphabet.size()];
      switch (rng() % 3) {
        case 0:
          d[at] = c;
          break;
        case 1:
          d.insert(d.begin() + static_cast<std::ptrdiff_t>(at), c);
          break;
        default:
          d.erase(at, 1);
          break;
      }
    }
    Result<RobotItem> item = Status{};
    REQUIRE_NOTHROW(item = decode_robot_item(d));
    if (item.is_ok()) {
      ++accepted;
      if (const auto* js = std::get_if<JointStateItem>(&*item)) {
        CHECK(js->value.position.all_finite());
      }
      if (const auto* c = std::get_if<CartesianItem>(&*item)) {
        CHECK(is_rotation(c->value.X_RK.linear(), kRotationTolerance));
        CHECK(c->value.X_RK.translation().allFinite());
      }
    }
    Result<CommandItem> command = Status{};
    REQUIRE_NOTHROW(command = decode_command(d));
    if (command.is_ok()) {
      ++accepted;
      if (const auto* s = std::get_if<ServoJp>(&*command)) CHECK(s->goal.all_finite());
    }
  }
  // Some mutations (a changed digit) stay valid: the loop did exercise the accepting path.
  CHECK(accepted > 0);
}

}  // namespace needlepick::crtk_json
