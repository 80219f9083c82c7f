#include "evaluation/report.h"

#include <fstream>
#include <stdexcept>
#include <string>
#include <system_error>

#include "evaluation/report_parts.h"

namespace needlepick::evaluation {
namespace {

void write_file(const std::filesystem::path& path, const std::string& content) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (out) out.write(content.data(), static_cast<std::streamsize>(content.size()));
  if (out) out.close();
  if (!out) throw std::runtime_error("evaluation report: cannot write " + path.string());
}

}  // namespace

void write_report(const nlohmann::json& results, const std::filesystem::path& out_dir) {
  const report::ReportResults parsed = report::parse_report_results(results);  // before the disk
  const std::string markdown = report::markdown(parsed);
  const std::string box = report::box_plot(parsed.modes);
  const std::string grasp = report::grasp_plot(parsed.modes);
  const std::string dump = results.dump(2) + "\n";

  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec) {
    throw std::runtime_error("evaluation report: cannot create " + out_dir.string() + ": " +
                             ec.message());
  }
  write_file(out_dir / "report.json", dump);
  write_file(out_dir / "report.md", markdown);
  write_file(out_dir / "approach_error.svg", box);
  write_file(out_dir / "grasp_error.svg", grasp);
}

}  // namespace needlepick::evaluation
