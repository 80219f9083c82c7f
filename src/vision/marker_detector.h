// Colour segmentation of the needle's green marker bands in one image: HSV thresholds,
// morphological clean-up, connected components with area and shape gates, sub-pixel centroids
// weighted by greenness. Works on the whole image (automatic initialisation, recovery) or only
// inside search windows (tracking), reusing its buffers so that the steady state does not
// allocate.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

namespace needlepick {

struct MarkerDetectorConfig {
  /// Hue range of the marker green, in degrees on the 0–360 circle (converted to OpenCV's
  /// 0–180 scale). Pink/red tissue sits near 330–20°, so it never enters. Defaults 75°, 165°.
  double hue_min_deg = 75.0;
  double hue_max_deg = 165.0;
  /// Saturation range, as a fraction in [0, 1]. The minimum rejects grey metal and specular
  /// highlights, which are unsaturated. Defaults 0.30, 1.0.
  double saturation_min = 0.30;
  double saturation_max = 1.0;
  /// Value (brightness) range, fraction in [0, 1]. The low minimum keeps markers under the
  /// paper's dim light (30/100). Defaults 0.10, 1.0.
  double value_min = 0.10;
  double value_max = 1.0;
  /// Side of the square kernel of a morphological opening (removes specks) and closing (fills
  /// holes left by highlights); 0 or 1 disables. Opening is off by default because at 80–150 mm
  /// a 0.7 mm wire is only 2–4 px wide and a 3 px opening would erase it; the area gate removes
  /// specks instead. Unit: px. Defaults 0 and 3.
  int open_kernel_px = 0;
  int close_kernel_px = 3;
  /// Accepted blob area. Unit: px². Defaults 6, 6000.
  double min_area_px = 6.0;
  double max_area_px = 6000.0;
  /// Smallest ratio of blob area to its bounding-box area (rejects sprawling, ragged regions).
  /// Default 0.2.
  double min_fill_ratio = 0.2;
  /// Largest ratio of the blob's major to minor standard deviation; a 2 mm band on a 0.7 mm
  /// wire is at most ~3, long green edges and threads are far more. Default 6.
  double max_elongation = 6.0;
  /// Smallest mean greenness, (G − max(R, B)) / 255 over the blob. Default 0.06.
  double min_greenness = 0.06;
  /// At most this many blobs (largest first) are kept per full-image search. Default 8.
  int max_blobs = 8;
};

/// One green blob.
struct MarkerBlob {
  /// Greenness-weighted centroid in (distorted) image pixels; pixel centres are integers.
  cv::Point2d centroid_px;
  /// Pixel count of the blob. Unit: px².
  double area_px = 0.0;
  cv::Rect bbox;
  /// Mean (G − max(R, B)) / 255, in [0, 1].
  double greenness = 0.0;
  /// Major / minor standard deviation, ≥ 1.
  double elongation = 1.0;
  /// Unit direction of the major axis (sign arbitrary) and the length of a uniform bar with the
  /// blob's major-axis variance, sqrt(12·λ_max). A band partly hidden by the instrument is
  /// shorter than the same band in the other eye. Unit: px.
  cv::Point2d axis{1.0, 0.0};
  double length_px = 0.0;
};

class MarkerDetector {
 public:
  /// Throws std::invalid_argument naming the field for an inconsistent configuration.
  explicit MarkerDetector(const MarkerDetectorConfig& config = {});

  const MarkerDetectorConfig& config() const { return config_; }

  /// Searches the whole 8-bit BGR image; `out` is replaced, largest blobs first.
  void detect(const cv::Mat& bgr, std::vector<MarkerBlob>& out);
  /// Searches only inside `windows` (clipped to the image); `out` is replaced. A blob cut by a
  /// window edge is re-measured in a window grown around it, so centroids are never biased by
  /// the crop. Blobs seen through two overlapping windows are reported once.
  void detect_in_windows(const cv::Mat& bgr, const std::vector<cv::Rect>& windows,
                         std::vector<MarkerBlob>& out);

 private:
  /// Appends the blobs inside `roi`; returns true when one touches an inner edge of the roi.
  bool detect_roi(const cv::Mat& bgr, const cv::Rect& roi, std::vector<MarkerBlob>& out,
                  std::vector<cv::Rect>* clipped);
  /// Segments the marker colour inside `roi` (HSV threshold, then opening and closing) and
  /// labels its components into `labels` (a view of labels_) and stats_; returns the label count.
  int label_components(const cv::Mat& image, const cv::Rect& roi, cv::Mat& labels);
  /// Measures component `label` (box in roi coordinates) into `blob` in image coordinates;
  /// false when the greenness or elongation gate rejects it.
  bool measure_blob(const cv::Mat& image, const cv::Mat& labels, int label, const cv::Rect& box,
                    cv::Point roi_tl, double area, MarkerBlob& blob) const;
  void ensure_buffers(cv::Size size);

  MarkerDetectorConfig config_;
  cv::Scalar hsv_low_;
  cv::Scalar hsv_high_;
  cv::Mat open_kernel_;
  cv::Mat close_kernel_;
  // Full-size buffers; windows work on views of them so their sizes never change.
  cv::Mat hsv_;
  cv::Mat mask_;
  cv::Mat mask_tmp_;
  cv::Mat labels_;
  cv::Mat stats_;
  cv::Mat centroids_;
  std::vector<MarkerBlob> scratch_;
  std::vector<cv::Rect> clipped_;
};

}  // namespace needlepick
