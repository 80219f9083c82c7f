// The evaluation report (`evaluate --out DIR`): from the results object that
// `needlepick evaluate` prints (see docs/evaluation.md for its fields), writes
//   report.json          the results object itself, pretty-printed;
//   report.md            a summary table (ours with the tool loop on, off, and the paper's
//                        figures), the outcome counts, the path-planning repetition table in the
//                        paper's Table I format (ideal vs reached tool-tip position in W, error),
//                        the per-trial table, and links to the plots;
//   approach_error.svg   the paper's box plot: signed approach error per W axis (x, y, z), with
//                        the tool loop on and off side by side;
//   grasp_error.svg      grasp error per trial (tool loop on and off), with the 1 mm goal line.
// Plots are plain SVG written here (no plotting library in Debian's C++ archive is worth the
// dependency for two charts).
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

namespace needlepick::evaluation {

/// Writes the four files into `out_dir` (created if missing). Throws std::runtime_error naming
/// the file on an I/O failure, and std::invalid_argument naming the field when `results` lacks
/// one the report needs.
void write_report(const nlohmann::json& results, const std::filesystem::path& out_dir);

/// The Markdown text of report.md (exposed for tests).
std::string report_markdown(const nlohmann::json& results);

/// The SVG text of the box plot (exposed for tests).
std::string approach_error_svg(const nlohmann::json& results);

}  // namespace needlepick::evaluation
