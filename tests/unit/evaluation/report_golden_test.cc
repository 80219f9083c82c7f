// The report of a saved results object, byte for byte: tests/data/evaluation/report/results.json
// (cut down from `evaluate --methods paper,needlepick`, `evaluate` with its tool-loop-off
// comparison and `evaluate --faults all`, with a null grasp error and a reason to escape) and the
// report.md and plots written from it. After an intended change to the report, the test leaves
// the new files in the directory it names, to be reviewed and copied over the saved ones.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "evaluation/report.h"

namespace {

const std::filesystem::path kGolden =
    std::filesystem::path(NEEDLEPICK_SOURCE_DIR) / "tests/data/evaluation/report";

std::string read_file(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  REQUIRE(in);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

TEST_CASE("The report of the saved results is the saved report, byte for byte", "[evaluation]") {
  const auto results = nlohmann::json::parse(read_file(kGolden / "results.json"));
  const auto out = std::filesystem::temp_directory_path() / "needlepick_report_golden_test";
  std::filesystem::remove_all(out);
  needlepick::evaluation::write_report(results, out);
  INFO("written to " << out.string());
  for (const char* name : {"report.md", "approach_error.svg", "grasp_error.svg"}) {
    INFO(name);
    CHECK(read_file(out / name) == read_file(kGolden / name));
  }
}
