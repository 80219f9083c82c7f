#include "vision/marker_detector.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>

#include "core/field_check.h"

namespace needlepick {
namespace {

// Rounds of growing a window around blobs its edge cuts, and the least margin per round.
constexpr int kMaxGrowRounds = 3;
constexpr int kMinGrowMargin_px = 8;

// Morphology on a view of a larger buffer must not read the stale pixels around the view; with
// the default border value the window edge neither erodes nor dilates the mask, so a blob cut by
// the window still touches its edge and is re-measured.
constexpr int kIsolatedBorder = cv::BORDER_CONSTANT | cv::BORDER_ISOLATED;

/// Sums over one component's pixels: greenness-weighted for the centroid, unweighted for shape.
struct BlobMoments {
  double w_sum = 0.0, wx = 0.0, wy = 0.0;
  double n = 0.0, sx = 0.0, sy = 0.0, sxx = 0.0, syy = 0.0, sxy = 0.0;
};

/// Greenness-weighted moments: OpenCV's component centroids weight every mask pixel equally,
/// which throws away the sub-pixel information in the blurred, anti-aliased band edges. Shape
/// moments stay unweighted so the elongation gate does not depend on shading.
BlobMoments accumulate_moments(const cv::Mat& image, const cv::Mat& labels, int label,
                               const cv::Rect& box) {
  BlobMoments m;
  for (int y = box.y; y < box.y + box.height; ++y) {
    const int* lab = labels.ptr<int>(y);
    const cv::Vec3b* px = image.ptr<cv::Vec3b>(y);
    for (int x = box.x; x < box.x + box.width; ++x) {
      if (lab[x] != label) continue;
      const int g = px[x][1];
      const int other = std::max(px[x][0], px[x][2]);
      const double w = g > other ? static_cast<double>(g - other) : 0.0;
      m.w_sum += w;
      m.wx += w * x;
      m.wy += w * y;
      m.n += 1.0;
      m.sx += x;
      m.sy += y;
      m.sxx += static_cast<double>(x) * x;
      m.syy += static_cast<double>(y) * y;
      m.sxy += static_cast<double>(x) * y;
    }
  }
  return m;
}

/// A component box (roi coordinates) touching an edge of the roi that is not an edge of the
/// image: the roi cuts the blob, so its measurement would be biased.
bool cut_by_roi(const cv::Rect& box, const cv::Rect& roi, cv::Size image_size) {
  return (box.x == 0 && roi.x > 0) || (box.y == 0 && roi.y > 0) ||
         (box.x + box.width == roi.width && roi.x + roi.width < image_size.width) ||
         (box.y + box.height == roi.height && roi.y + roi.height < image_size.height);
}

}  // namespace

MarkerDetector::MarkerDetector(const MarkerDetectorConfig& config) : config_(config) {
  const FieldCheck require("marker detector");
  require(config.hue_min_deg >= 0.0 && config.hue_max_deg <= 360.0 &&
              config.hue_min_deg < config.hue_max_deg,
          "hue_min_deg/hue_max_deg", "need 0 <= min < max <= 360");
  require(config.saturation_min >= 0.0 && config.saturation_max <= 1.0 &&
              config.saturation_min < config.saturation_max,
          "saturation_min/saturation_max", "need 0 <= min < max <= 1");
  require(config.value_min >= 0.0 && config.value_max <= 1.0 && config.value_min < config.value_max,
          "value_min/value_max", "need 0 <= min < max <= 1");
  require(config.open_kernel_px >= 0 && config.open_kernel_px <= 15, "open_kernel_px",
          "must be in [0, 15]");
  require(config.close_kernel_px >= 0 && config.close_kernel_px <= 15, "close_kernel_px",
          "must be in [0, 15]");
  require(config.min_area_px >= 1.0 && config.min_area_px < config.max_area_px,
          "min_area_px/max_area_px", "need 1 <= min < max");
  require(config.min_fill_ratio >= 0.0 && config.min_fill_ratio <= 1.0, "min_fill_ratio",
          "must be in [0, 1]");
  require(config.max_elongation >= 1.0, "max_elongation", "must be >= 1");
  require(config.min_greenness >= 0.0 && config.min_greenness < 1.0, "min_greenness",
          "must be in [0, 1)");
  require(config.max_blobs >= 1 && config.max_blobs <= 64, "max_blobs", "must be in [1, 64]");

  // OpenCV stores 8-bit hue as degrees / 2 and saturation, value on 0..255.
  hsv_low_ =
      cv::Scalar(std::floor(config.hue_min_deg / 2.0), std::ceil(config.saturation_min * 255.0),
                 std::ceil(config.value_min * 255.0));
  hsv_high_ =
      cv::Scalar(std::ceil(config.hue_max_deg / 2.0), std::floor(config.saturation_max * 255.0),
                 std::floor(config.value_max * 255.0));
  if (config.open_kernel_px > 1) {
    open_kernel_ = cv::getStructuringElement(
        cv::MORPH_RECT, cv::Size(config.open_kernel_px, config.open_kernel_px));
  }
  if (config.close_kernel_px > 1) {
    close_kernel_ = cv::getStructuringElement(
        cv::MORPH_RECT, cv::Size(config.close_kernel_px, config.close_kernel_px));
  }
}

void MarkerDetector::ensure_buffers(cv::Size size) {
  hsv_.create(size, CV_8UC3);
  mask_.create(size, CV_8UC1);
  mask_tmp_.create(size, CV_8UC1);
  labels_.create(size, CV_32SC1);
}

void MarkerDetector::detect(const cv::Mat& bgr, std::vector<MarkerBlob>& out) {
  CV_Assert(bgr.type() == CV_8UC3);
  ensure_buffers(bgr.size());
  out.clear();
  detect_roi(bgr, cv::Rect(0, 0, bgr.cols, bgr.rows), out, nullptr);
  std::sort(out.begin(), out.end(),
            [](const MarkerBlob& a, const MarkerBlob& b) { return a.area_px > b.area_px; });
  if (out.size() > static_cast<std::size_t>(config_.max_blobs)) {
    out.resize(static_cast<std::size_t>(config_.max_blobs));
  }
}

void MarkerDetector::detect_in_windows(const cv::Mat& bgr, const std::vector<cv::Rect>& windows,
                                       std::vector<MarkerBlob>& out) {
  CV_Assert(bgr.type() == CV_8UC3);
  ensure_buffers(bgr.size());
  out.clear();
  const cv::Rect image(0, 0, bgr.cols, bgr.rows);
  for (const cv::Rect& window : windows) {
    const cv::Rect roi = window & image;
    if (roi.area() == 0) continue;
    scratch_.clear();
    clipped_.clear();
    if (detect_roi(bgr, roi, scratch_, &clipped_)) {
      // Re-measure in a window that contains every clipped blob with room to spare; a thin
      // sliver of a band at the edge gives a small margin, so grow until nothing is cut (a
      // band measured cut would be a second, shorter copy of the one its own window sees).
      cv::Rect grown = roi;
      for (int round = 0; round < kMaxGrowRounds && !clipped_.empty(); ++round) {
        for (const cv::Rect& b : clipped_) {
          const int margin = std::max({b.width, b.height, kMinGrowMargin_px});
          grown |=
              cv::Rect(b.x - margin, b.y - margin, b.width + 2 * margin, b.height + 2 * margin);
        }
        grown &= image;
        scratch_.clear();
        clipped_.clear();
        const bool last = round + 1 == kMaxGrowRounds;
        detect_roi(bgr, grown, scratch_, last ? nullptr : &clipped_);
      }
    }
    const auto earlier = static_cast<std::ptrdiff_t>(out.size());
    for (const MarkerBlob& blob : scratch_) {
      // Overlapping windows see the same band twice: a blob whose box overlaps one from
      // another window is that band (two bands never overlap in the image), and the larger
      // measurement is kept. Pieces within one window are separate components and all stay.
      const auto same = std::find_if(out.begin(), out.begin() + earlier, [&](const MarkerBlob& o) {
        return (o.bbox & blob.bbox).area() > 0;
      });
      if (same == out.begin() + earlier) {
        out.push_back(blob);
      } else if (blob.area_px > same->area_px) {
        *same = blob;
      }
    }
  }
}

bool MarkerDetector::detect_roi(const cv::Mat& bgr, const cv::Rect& roi,
                                std::vector<MarkerBlob>& out, std::vector<cv::Rect>* clipped) {
  const cv::Mat image = bgr(roi);
  cv::Mat labels = labels_(roi);
  const int count = label_components(image, roi, labels);
  bool any_clipped = false;
  for (int label = 1; label < count; ++label) {
    const int* s = stats_.ptr<int>(label);
    const double area = s[cv::CC_STAT_AREA];
    if (area < config_.min_area_px || area > config_.max_area_px) continue;
    const cv::Rect box(s[cv::CC_STAT_LEFT], s[cv::CC_STAT_TOP], s[cv::CC_STAT_WIDTH],
                       s[cv::CC_STAT_HEIGHT]);
    if (area < config_.min_fill_ratio * box.area()) continue;
    if (clipped != nullptr && cut_by_roi(box, roi, bgr.size())) {
      clipped->push_back(box + roi.tl());
      any_clipped = true;
      continue;
    }
    MarkerBlob blob;
    if (measure_blob(image, labels, label, box, roi.tl(), area, blob)) out.push_back(blob);
  }
  return any_clipped;
}

int MarkerDetector::label_components(const cv::Mat& image, const cv::Rect& roi, cv::Mat& labels) {
  cv::Mat hsv = hsv_(roi);
  cv::Mat mask = mask_(roi);
  cv::Mat tmp = mask_tmp_(roi);
  cv::cvtColor(image, hsv, cv::COLOR_BGR2HSV);
  cv::inRange(hsv, hsv_low_, hsv_high_, mask);
  if (!open_kernel_.empty()) {
    cv::morphologyEx(mask, tmp, cv::MORPH_OPEN, open_kernel_, cv::Point(-1, -1), 1, kIsolatedBorder,
                     cv::morphologyDefaultBorderValue());
    tmp.copyTo(mask);
  }
  if (!close_kernel_.empty()) {
    cv::morphologyEx(mask, tmp, cv::MORPH_CLOSE, close_kernel_, cv::Point(-1, -1), 1,
                     kIsolatedBorder, cv::morphologyDefaultBorderValue());
    tmp.copyTo(mask);
  }
  return cv::connectedComponentsWithStats(mask, labels, stats_, centroids_, 8, CV_32S);
}

bool MarkerDetector::measure_blob(const cv::Mat& image, const cv::Mat& labels, int label,
                                  const cv::Rect& box, cv::Point roi_tl, double area,
                                  MarkerBlob& blob) const {
  const BlobMoments m = accumulate_moments(image, labels, label, box);
  const double greenness = m.w_sum / (255.0 * m.n);
  if (greenness < config_.min_greenness || m.w_sum <= 0.0) return false;
  const double mx = m.sx / m.n, my = m.sy / m.n;
  const double cxx = m.sxx / m.n - mx * mx + 1.0 / 12.0;  // + pixel footprint variance
  const double cyy = m.syy / m.n - my * my + 1.0 / 12.0;
  const double cxy = m.sxy / m.n - mx * my;
  const double half_trace = 0.5 * (cxx + cyy);
  const double disc = std::sqrt(std::max(0.0, 0.25 * (cxx - cyy) * (cxx - cyy) + cxy * cxy));
  const double lambda_max = half_trace + disc;
  const double lambda_min = std::max(half_trace - disc, 1e-6);
  const double elongation = std::sqrt(lambda_max / lambda_min);
  if (elongation > config_.max_elongation) return false;

  blob.centroid_px = cv::Point2d(roi_tl.x + m.wx / m.w_sum, roi_tl.y + m.wy / m.w_sum);
  blob.area_px = area;
  blob.bbox = box + roi_tl;
  blob.greenness = greenness;
  blob.elongation = elongation;
  // Eigenvector of the covariance for λ_max: (cxy, λ_max − cxx), or the x axis when round.
  const cv::Point2d v = std::abs(cxy) > 1e-12 ? cv::Point2d(cxy, lambda_max - cxx)
                        : cxx >= cyy          ? cv::Point2d(1.0, 0.0)
                                              : cv::Point2d(0.0, 1.0);
  blob.axis = v / cv::norm(v);
  blob.length_px = std::sqrt(12.0 * lambda_max);
  return true;
}

}  // namespace needlepick
