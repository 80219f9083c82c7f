// The report's plots, plain SVG: the approach-error box plot and the per-trial grasp error.
#include "evaluation/report.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "evaluation/report_parts.h"

namespace needlepick::evaluation {
namespace report {
namespace {

// SVG. Coordinates are printed with 2 decimals; a non-finite one (which the data filtering above
// should make impossible) is printed as 0 so that the file stays valid.

std::string num(double v) {
  if (!std::isfinite(v)) v = 0.0;
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", v);
  return buf;
}

/// Maps a data interval onto a pixel interval (for y, r0 is the bottom).
struct LinearScale {
  double d0, d1, r0, r1;
  double operator()(double v) const { return r0 + (v - d0) / (d1 - d0) * (r1 - r0); }
};

/// Round tick values (1, 2, 5 × 10^k) covering [lo, hi]; lo < hi.
std::vector<double> nice_ticks(double lo, double hi, int target = 6) {
  const double raw = (hi - lo) / target;
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  const double r = raw / magnitude;
  const double step = (r < 1.5 ? 1.0 : r < 3.0 ? 2.0 : r < 7.0 ? 5.0 : 10.0) * magnitude;
  const double first = std::floor(lo / step), last = std::ceil(hi / step);
  std::vector<double> ticks;
  for (double k = first; k <= last; k += 1.0) {  // multiples of `step`, without accumulated drift
    ticks.push_back(k == 0.0 ? 0.0 : k * step);
  }
  return ticks;
}

std::string tick_label(double v, double step) {
  const int decimals =
      step >= 1.0 ? 0 : std::min(3, static_cast<int>(std::ceil(-std::log10(step) - 1e-9)));
  return fixed(v, decimals);
}

class Svg {
 public:
  Svg(double width, double height) {
    out_ << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << num(width) << "\" height=\""
         << num(height) << "\" viewBox=\"0 0 " << num(width) << ' ' << num(height)
         << "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  }

  void line(double x1, double y1, double x2, double y2, std::string_view stroke, double width,
            std::string_view extra = "") {
    out_ << "<line x1=\"" << num(x1) << "\" y1=\"" << num(y1) << "\" x2=\"" << num(x2) << "\" y2=\""
         << num(y2) << "\" stroke=\"" << stroke << "\" stroke-width=\"" << num(width) << '"'
         << (extra.empty() ? "" : " ") << extra << "/>\n";
  }

  void text(double x, double y, std::string_view content, std::string_view extra = "") {
    out_ << "<text x=\"" << num(x) << "\" y=\"" << num(y) << '"' << (extra.empty() ? "" : " ")
         << extra << '>' << xml_escape(content) << "</text>\n";
  }

  /// Any other element, written as given (attributes already formatted by the caller).
  void raw(std::string_view element) { out_ << element << '\n'; }

  std::string finish() {
    out_ << "</svg>\n";
    return out_.str();
  }

 private:
  std::ostringstream out_;
};

/// A square legend swatch drawn as a path (the box plot's only <rect> elements are its boxes).
std::string swatch(double x, double y, double size, std::string_view colour) {
  return "<path d=\"M" + num(x) + ' ' + num(y) + "h" + num(size) + "v" + num(size) + "h-" +
         num(size) + "z\" fill=\"" + std::string(colour) + "\"/>";
}

void legend(Svg& svg, const std::vector<ReportMode>& modes, double right, double y) {
  double x = right;
  for (auto it = modes.rbegin(); it != modes.rend(); ++it) {
    x -= 12.0 + 8.0 * static_cast<double>(it->name.size()) + 16.0;
    svg.raw(swatch(x, y - 10.0, 10.0, it->colour));
    svg.text(x + 14.0, y, it->name);
  }
}

/// The y axis: a gridline and a label at each tick, the axis line, and the rotated axis title.
void y_axis(Svg& svg, const LinearScale& y, const std::vector<double>& ticks, double left,
            double right, std::string_view label) {
  const double step = ticks.size() > 1 ? ticks[1] - ticks[0] : 1.0;
  for (double t : ticks) {
    svg.line(left, y(t), right, y(t), "#dddddd", 1.0);
    svg.text(left - 6.0, y(t) + 4.0, tick_label(t, step), "text-anchor=\"end\"");
  }
  svg.line(left, y(ticks.front()), left, y(ticks.back()), "#333333", 1.0);
  const double mid = 0.5 * (y(ticks.front()) + y(ticks.back()));
  svg.text(18.0, mid, label,
           "text-anchor=\"middle\" transform=\"rotate(-90 18 " + num(mid) + ")\"");
}

/// Deterministic jitter in [-0.5, 0.5): the golden-ratio sequence spreads points evenly.
double jitter(std::size_t i) {
  const double v = static_cast<double>(i + 1) * 0.6180339887498949;
  return v - std::floor(v) - 0.5;
}

}  // namespace

std::string box_plot(const std::vector<ReportMode>& modes) {
  constexpr double kWidth = 720.0, kHeight = 440.0;
  constexpr double kLeft = 70.0, kRight = 700.0, kTop = 60.0, kBottom = 380.0;

  double lo = 0.0, hi = 0.0;  // the range always shows the zero line
  for (const ReportMode& m : modes) {
    for (const auto& box : m.approach_box_mm) {
      if (box) lo = std::min(lo, box->min), hi = std::max(hi, box->max);
    }
  }
  if (hi - lo < 1e-6) lo -= 1.0, hi += 1.0;
  const double pad = 0.05 * (hi - lo);
  const auto ticks = nice_ticks(lo - pad, hi + pad);
  const LinearScale y{ticks.front(), ticks.back(), kBottom, kTop};

  Svg svg(kWidth, kHeight);
  svg.text(kWidth / 2.0, 24.0, "Signed approach error per W axis",
           "text-anchor=\"middle\" font-size=\"15\"");
  legend(svg, modes, kRight, 46.0);
  y_axis(svg, y, ticks, kLeft, kRight, "approach error (mm)");
  svg.line(kLeft, y(0.0), kRight, y(0.0), "#000000", 1.2);

  const double group = (kRight - kLeft) / 3.0;
  const double box_width = group * 0.26;
  for (std::size_t axis = 0; axis < 3; ++axis) {
    const double centre = kLeft + group * (static_cast<double>(axis) + 0.5);
    svg.text(centre, kBottom + 20.0, kAxes[axis], "text-anchor=\"middle\" font-size=\"14\"");
    for (std::size_t k = 0; k < modes.size(); ++k) {
      const double offset = (static_cast<double>(k) - 0.5 * static_cast<double>(modes.size() - 1));
      const double x = centre + offset * box_width * 1.35;
      const auto& box = modes[k].approach_box_mm[axis];
      if (!box) {
        svg.text(x, y(0.0) - 6.0, "no data", "text-anchor=\"middle\" fill=\"#777777\"");
        continue;
      }
      const std::string& c = modes[k].colour;
      // Whiskers min..p25 and p75..max, with caps.
      svg.line(x, y(box->min), x, y(box->p25), "#333333", 1.0);
      svg.line(x, y(box->p75), x, y(box->max), "#333333", 1.0);
      svg.line(x - box_width / 4.0, y(box->min), x + box_width / 4.0, y(box->min), "#333333", 1.0);
      svg.line(x - box_width / 4.0, y(box->max), x + box_width / 4.0, y(box->max), "#333333", 1.0);
      const double top = y(box->p75), height = std::max(y(box->p25) - top, 1.0);
      svg.raw("<rect x=\"" + num(x - box_width / 2.0) + "\" y=\"" + num(top) + "\" width=\"" +
              num(box_width) + "\" height=\"" + num(height) + "\" fill=\"" + c +
              "\" fill-opacity=\"0.6\" stroke=\"" + c + "\" stroke-width=\"1.5\"><title>" +
              xml_escape(std::string(kAxes[axis]) + ", " + modes[k].name + ": median " +
                         fixed(box->median) + ", p25 " + fixed(box->p25) + ", p75 " +
                         fixed(box->p75) + ", min " + fixed(box->min) + ", max " + fixed(box->max) +
                         " mm (" +
                         (box->count > 0 ? "n " + std::to_string(box->count)
                                         : std::string("from the aggregates")) +
                         ")") +
              "</title></rect>");
      svg.line(x - box_width / 2.0, y(box->median), x + box_width / 2.0, y(box->median), "#111111",
               2.5);
      const auto& points = modes[k].approach_samples_mm[axis];
      for (std::size_t i = 0; i < points.size(); ++i) {
        svg.raw("<circle cx=\"" + num(x + jitter(i) * box_width * 0.7) + "\" cy=\"" +
                num(y(points[i])) + "\" r=\"2.5\" fill=\"#222222\" fill-opacity=\"0.65\"/>");
      }
      svg.text(x, kBottom + 36.0, box->count > 0 ? "n " + std::to_string(box->count) : "aggregates",
               "text-anchor=\"middle\" font-size=\"10\" fill=\"#555555\"");
    }
  }
  svg.text((kLeft + kRight) / 2.0, kHeight - 8.0, "W axis", "text-anchor=\"middle\"");
  return svg.finish();
}

std::string grasp_plot(const std::vector<ReportMode>& modes) {
  constexpr double kWidth = 720.0, kHeight = 380.0, kGoal_mm = 1.0;
  constexpr double kLeft = 70.0, kRight = 700.0, kMissBand = 66.0, kTop = 88.0, kBottom = 320.0;

  std::size_t n = 0;
  double hi = kGoal_mm;
  for (const ReportMode& m : modes) {
    n = std::max(n, m.trials.size());
    for (const ReportTrial& t : m.trials) {
      if (t.grasp_error_mm) hi = std::max(hi, *t.grasp_error_mm);
    }
  }
  const auto ticks = nice_ticks(0.0, hi * 1.1);
  const LinearScale y{ticks.front(), ticks.back(), kBottom, kTop};

  Svg svg(kWidth, kHeight);
  svg.text(kWidth / 2.0, 22.0, "Grasp error per trial", "text-anchor=\"middle\" font-size=\"15\"");
  legend(svg, modes, kRight, 42.0);
  y_axis(svg, y, ticks, kLeft, kRight, "grasp error (mm)");
  svg.line(kLeft, y(0.0), kRight, y(0.0), "#333333", 1.0);
  // Trials without a grasp error (missed or aborted) are drawn in a band above the axis.
  svg.line(kLeft, kMissBand, kRight, kMissBand, "#eeeeee", 14.0);
  svg.text(kLeft - 6.0, kMissBand + 4.0, "miss", "text-anchor=\"end\" fill=\"#555555\"");

  // The goal line goes over the data so that no stem hides it; its label has a white halo.
  const auto goal_line = [&] {
    svg.line(kLeft, y(kGoal_mm), kRight, y(kGoal_mm), "#d62728", 1.5, "stroke-dasharray=\"6 4\"");
    svg.text(kRight - 2.0, y(kGoal_mm) - 5.0, "goal 1 mm",
             "text-anchor=\"end\" fill=\"#d62728\" stroke=\"#ffffff\" stroke-width=\"3\" "
             "paint-order=\"stroke\"");
  };
  if (n == 0) {
    goal_line();
    svg.text((kLeft + kRight) / 2.0, (kTop + kBottom) / 2.0, "no trials",
             "text-anchor=\"middle\" fill=\"#777777\"");
    return svg.finish();
  }
  const double band = (kRight - kLeft) / static_cast<double>(n);
  const std::size_t label_every = (n + 19) / 20;  // at most 20 trial labels
  for (std::size_t k = 0; k < modes.size(); ++k) {
    const std::vector<ReportTrial>& trials = modes[k].trials;
    const std::string& c = modes[k].colour;
    const double offset = (static_cast<double>(k) - 0.5 * static_cast<double>(modes.size() - 1)) *
                          std::min(band * 0.3, 8.0);
    for (std::size_t i = 0; i < trials.size(); ++i) {
      const ReportTrial& t = trials[i];
      const double x = kLeft + band * (static_cast<double>(i) + 0.5) + offset;
      const std::optional<double>& e = t.grasp_error_mm;
      const std::string title = "<title>" +
                                xml_escape("trial " + integer(t.trial) + ", " + modes[k].name +
                                           ": " + t.outcome + (e ? ", " + fixed(e) + " mm" : "")) +
                                "</title>";
      if (e) {
        svg.line(x, y(0.0), x, y(*e), c, 1.5);
        svg.raw("<circle cx=\"" + num(x) + "\" cy=\"" + num(y(*e)) + "\" r=\"3.5\" fill=\"" + c +
                "\">" + title + "</circle>");
      } else {
        svg.raw("<path d=\"M" + num(x - 4.0) + ' ' + num(kMissBand - 4.0) +
                "l8 8m0 -8l-8 8\" stroke=\"" + c + "\" stroke-width=\"2\" fill=\"none\">" + title +
                "</path>");
      }
    }
  }
  goal_line();
  for (std::size_t i = 0; i < n; i += label_every) {
    const std::vector<ReportTrial>& trials = modes.front().trials;
    const auto trial = i < trials.size() ? trials[i].trial : std::nullopt;
    svg.text(kLeft + band * (static_cast<double>(i) + 0.5), kBottom + 16.0,
             trial ? integer(trial) : std::to_string(i), "text-anchor=\"middle\" font-size=\"10\"");
  }
  svg.text((kLeft + kRight) / 2.0, kHeight - 14.0, "trial", "text-anchor=\"middle\"");
  return svg.finish();
}

}  // namespace report

std::string approach_error_svg(const nlohmann::json& results) {
  return report::box_plot(report::parse_report_results(results).modes);
}

}  // namespace needlepick::evaluation
