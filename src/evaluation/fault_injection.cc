#include "evaluation/fault_injection.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "vision/stereo_rig.h"

namespace needlepick::evaluation {
namespace {

constexpr double kFrameDropProbability = 0.2;
constexpr double kKinematicPi = 3.14159265358979323846;

struct Named {
  FaultKind kind;
  std::string_view name;
};
constexpr std::array<Named, 9> kNames{{{FaultKind::kNone, "none"},
                                       {FaultKind::kOcclusion, "occlusion"},
                                       {FaultKind::kMarkerLost, "marker_lost"},
                                       {FaultKind::kFrameDrop, "frame_drop"},
                                       {FaultKind::kFreeze, "freeze"},
                                       {FaultKind::kLatency, "latency"},
                                       {FaultKind::kDesync, "desync"},
                                       {FaultKind::kKinematicBias, "kinematic_bias"},
                                       {FaultKind::kNeedleMoves, "needle_moves"}}};

std::string valid_names() {
  std::string s = "all";
  for (FaultKind k : kAllFaultKinds) s += ", " + std::string(fault_kind_name(k));
  return s;
}

std::string seconds(Duration d) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", to_seconds(d));
  return buf;
}

}  // namespace

std::string_view fault_kind_name(FaultKind kind) {
  for (const Named& n : kNames) {
    if (n.kind == kind) return n.name;
  }
  return "none";
}

std::optional<FaultKind> fault_kind_from_name(std::string_view name) {
  for (const Named& n : kNames) {
    if (n.name == name) return n.kind;
  }
  return std::nullopt;
}

std::vector<FaultKind> parse_fault_list(std::string_view list) {
  if (list == "all") return {kAllFaultKinds.begin(), kAllFaultKinds.end()};
  std::vector<FaultKind> out;
  std::size_t begin = 0;
  while (begin <= list.size()) {
    const std::size_t comma = std::min(list.find(',', begin), list.size());
    const std::string_view name = list.substr(begin, comma - begin);
    const std::optional<FaultKind> kind = fault_kind_from_name(name);
    if (!kind || *kind == FaultKind::kNone) {
      throw std::invalid_argument("unknown fault kind \"" + std::string(name) +
                                  "\" (valid: " + valid_names() + ")");
    }
    if (std::find(out.begin(), out.end(), *kind) != out.end()) {
      throw std::invalid_argument("fault kind \"" + std::string(name) + "\" given twice");
    }
    out.push_back(*kind);
    begin = comma + 1;
  }
  return out;
}

bool fault_is_recoverable(FaultKind kind) { return kind != FaultKind::kMarkerLost; }

CameraFaults::CameraFaults(FaultKind kind, std::uint64_t seed, Timestamp t_first, Timestamp t_last,
                           Duration frame_period)
    : kind_(kind), rng_(seed ^ 0x5fa17ULL), frame_period_(frame_period) {
  auto uniform = [this](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng_);
  };
  auto integer = [this](int lo, int hi) {
    return std::uniform_int_distribution<int>(lo, hi)(rng_);
  };
  const double first_s = to_seconds(t_first);
  const double last_s = std::max(first_s, to_seconds(t_last));
  auto episode = [&](double min_s, double max_s) {
    FaultEpisode e;
    const double begin = uniform(first_s, last_s);
    e.begin = from_seconds(begin);
    e.end = from_seconds(begin + uniform(min_s, max_s));
    return e;
  };
  switch (kind) {
    case FaultKind::kOcclusion: {
      const int n = integer(2, 3);
      for (int i = 0; i < n; ++i) {
        FaultEpisode e = episode(0.2, 1.0);
        const int first = integer(0, 2);
        e.marker_mask = 1u << first;
        if (integer(0, 1) == 1) {  // two neighbouring markers
          e.marker_mask |= 1u << (first == 2 ? 1 : first + 1);
        }
        e.angle_rad = uniform(0.0, kKinematicPi);
        episodes_.push_back(e);
      }
      break;
    }
    case FaultKind::kMarkerLost: {
      FaultEpisode e;
      e.begin = Timestamp{0};
      e.end = from_seconds(1e9);
      e.marker_mask = 1u << integer(0, 2);
      e.angle_rad = uniform(0.0, kKinematicPi);
      episodes_.push_back(e);
      break;
    }
    case FaultKind::kFreeze:
      episodes_.push_back(episode(0.5, 2.0));
      break;
    case FaultKind::kLatency: {
      const int n = integer(2, 3);
      for (int i = 0; i < n; ++i) {
        FaultEpisode e = episode(0.2, 0.6);
        e.delay = from_seconds(uniform(0.1, 0.3));
        episodes_.push_back(e);
      }
      break;
    }
    case FaultKind::kDesync:
      for (int i = 0; i < 2; ++i) {
        FaultEpisode e = episode(1.0, 3.0);
        e.lag_frames = integer(1, 3);
        episodes_.push_back(e);
      }
      break;
    default:
      break;
  }
  std::sort(episodes_.begin(), episodes_.end(),
            [](const FaultEpisode& a, const FaultEpisode& b) { return a.begin < b.begin; });
}

const FaultEpisode* CameraFaults::active(Timestamp t) const {
  for (const FaultEpisode& e : episodes_) {
    if (t >= e.begin && t < e.end) return &e;
  }
  return nullptr;
}

void CameraFaults::paint_occluders(StereoFrame& frame, const sim_world::RenderTruth& truth,
                                   unsigned mask, double angle_rad) const {
  if (!truth.needle_present) return;
  // The shaft's width: 2.5 band lengths at the marker's scale (from the tip–middle distance in
  // pixels over the same distance in metres).
  const double d_m = (truth.p_E_markers[0] - truth.p_E_markers[1]).norm();
  for (Eye eye : {Eye::kLeft, Eye::kRight}) {
    cv::Mat& image = eye == Eye::kLeft ? frame.left : frame.right;
    const auto& px = truth.eye(eye).marker_px;
    const double d_px = std::hypot(px[0].x - px[1].x, px[0].y - px[1].y);
    const double px_per_m = d_m > 1e-6 ? d_px / d_m : 0.0;
    const int width = std::max(6, static_cast<int>(std::lround(0.005 * px_per_m)));
    for (std::size_t i = 0; i < px.size(); ++i) {
      if ((mask & (1u << i)) == 0) continue;
      // A dark instrument shaft entering from outside the image through the marker.
      const cv::Point2d c = px[i];
      const cv::Point2d dir(std::cos(angle_rad), std::sin(angle_rad));
      const double reach = 4.0 * (image.cols + image.rows);
      const cv::Point a(static_cast<int>(c.x), static_cast<int>(c.y));
      const cv::Point b(static_cast<int>(c.x + reach * dir.x),
                        static_cast<int>(c.y + reach * dir.y));
      // marker_lost hides that marker alone (a patch over it), an occlusion is a whole shaft.
      if (kind_ == FaultKind::kOcclusion) {
        cv::line(image, a, b, cv::Scalar(38, 36, 34), width, cv::LINE_AA);
      }
      cv::circle(image, a, width / 2, cv::Scalar(38, 36, 34), cv::FILLED, cv::LINE_AA);
    }
  }
}

const std::vector<StereoFrame>& CameraFaults::push(const StereoFrame& in,
                                                   const sim_world::RenderTruth& truth,
                                                   Timestamp now) {
  out_.clear();
  ++counters_.frames_in;
  const Timestamp t = in.capture_stamp;
  const FaultEpisode* e = active(t);
  StereoFrame frame = in;
  switch (kind_) {
    case FaultKind::kOcclusion:
    case FaultKind::kMarkerLost:
      if (e != nullptr) {
        frame.left = in.left.clone();
        frame.right = in.right.clone();
        paint_occluders(frame, truth, e->marker_mask, e->angle_rad);
        ++counters_.occluded;
      }
      break;
    case FaultKind::kFrameDrop:
      if (std::bernoulli_distribution(kFrameDropProbability)(rng_)) {
        ++counters_.dropped;
        return out_;
      }
      break;
    case FaultKind::kFreeze:
      if (e != nullptr) {
        if (frozen_episode_ != e) {
          frozen_episode_ = e;
          in.left.copyTo(frozen_left_);
          in.right.copyTo(frozen_right_);
        } else {
          frame.left = frozen_left_;
          frame.right = frozen_right_;
          ++counters_.frozen;
        }
      }
      break;
    case FaultKind::kDesync: {
      PastImage p;
      if (right_history_.size() >= 4) {
        p.image = std::move(right_history_.front().image);
        right_history_.pop_front();
      }
      in.right.copyTo(p.image);
      p.stamp = in.right_source_stamp;
      p.index = in.right_index;
      right_history_.push_back(std::move(p));
      if (e != nullptr) {
        const std::size_t lag = std::min<std::size_t>(static_cast<std::size_t>(e->lag_frames),
                                                      right_history_.size() - 1);
        const PastImage& old = right_history_[right_history_.size() - 1 - lag];
        frame.right = old.image.clone();
        frame.right_source_stamp = old.stamp;
        frame.right_index = old.index;
        if (lag > 0) ++counters_.desynced;
      }
      break;
    }
    case FaultKind::kLatency: {
      Pending p;
      p.frame = in;
      p.frame.left = in.left.clone();
      p.frame.right = in.right.clone();
      p.due = std::max(t + (e != nullptr ? e->delay : Duration{0}), last_due_);
      if (p.due > t) ++counters_.delayed;
      last_due_ = p.due;
      pending_.push_back(std::move(p));
      while (!pending_.empty() && pending_.front().due <= now) {
        out_.push_back(std::move(pending_.front().frame));
        pending_.pop_front();
      }
      counters_.delivered += out_.size();
      return out_;
    }
    default:
      break;
  }
  out_.push_back(std::move(frame));
  ++counters_.delivered;
  return out_;
}

std::string CameraFaults::describe(Timestamp t0) const {
  std::string s = std::string(fault_kind_name(kind_));
  if (kind_ == FaultKind::kFrameDrop) return s + " p=0.2";
  for (const FaultEpisode& e : episodes_) {
    s += kind_ == FaultKind::kMarkerLost
             ? " whole trial"
             : " [" + seconds(e.begin - t0) + ", " + seconds(e.end - t0) + "] s";
    if (e.marker_mask != 0) s += " markers 0x" + std::to_string(e.marker_mask);
    if (e.delay > Duration{0}) s += " delay " + seconds(e.delay) + " s";
    if (e.lag_frames > 0) s += " lag " + std::to_string(e.lag_frames) + " frames";
  }
  return s;
}

}  // namespace needlepick::evaluation
