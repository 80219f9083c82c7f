#include "vision/marker_identifier.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace needlepick {
namespace {

constexpr std::array<std::array<std::size_t, 3>, 6> kPermutations = {
    {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}}};

}  // namespace

MarkerIdentifier::MarkerIdentifier(const NeedleModel& model, const MarkerTrackerConfig& config)
    : model_(model),
      distance_tolerance_m_(config.distance_tolerance_m),
      memory_s_(config.identity_memory_s),
      memory_gate_m_(config.identity_memory_gate_m) {}

void MarkerIdentifier::reset() {
  memory_ = {};
  have_triple_ = false;
}

double MarkerIdentifier::model_distance_m(std::size_t a, std::size_t b) const {
  return model_.marker_distance_m(kAllMarkers[a], kAllMarkers[b]);
}

void MarkerIdentifier::remember(std::size_t m, const Vector3& p_E, Timestamp stamp) {
  memory_[m].valid = true;
  memory_[m].p_E = p_E;
  memory_[m].stamp = stamp;
}

void MarkerIdentifier::remember_triple(const std::array<Vector3, kMarkerCount>& p_E) {
  have_triple_ = true;
  triple_E_ = p_E;
}

bool MarkerIdentifier::recent(std::size_t m, Timestamp stamp) const {
  const Memory& mem = memory_[m];
  return mem.valid && stamp >= mem.stamp && to_seconds(stamp - mem.stamp) <= memory_s_;
}

bool MarkerIdentifier::any_recent(Timestamp stamp) const {
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    if (recent(m, stamp)) return true;
  }
  return false;
}

MarkerAssignment MarkerIdentifier::identify(const std::vector<PairCandidate>& pairs,
                                            Timestamp stamp) const {
  MarkerAssignment best;
  if (!name_triple(pairs, best) && !name_two(pairs, stamp, best)) name_one(pairs, stamp, best);
  return best;
}

bool MarkerIdentifier::name_triple(const std::vector<PairCandidate>& pairs,
                                   MarkerAssignment& best) const {
  const double tol = distance_tolerance_m_;
  double best_cost = std::numeric_limits<double>::infinity();
  const std::size_t n = pairs.size();
  for (std::size_t a = 0; a < n; ++a) {
    for (std::size_t b = a + 1; b < n; ++b) {
      if (pairs[a].left == pairs[b].left || pairs[a].right == pairs[b].right) continue;
      const double d_ab = (pairs[a].p_E - pairs[b].p_E).norm();
      for (std::size_t c = b + 1; c < n; ++c) {
        if (pairs[c].left == pairs[a].left || pairs[c].left == pairs[b].left ||
            pairs[c].right == pairs[a].right || pairs[c].right == pairs[b].right) {
          continue;
        }
        const double d_ac = (pairs[a].p_E - pairs[c].p_E).norm();
        const double d_bc = (pairs[b].p_E - pairs[c].p_E).norm();
        for (const auto& perm : kPermutations) {  // perm[k] = identity of pair a, b, c
          const double e1 = d_ab - model_distance_m(perm[0], perm[1]);
          const double e2 = d_ac - model_distance_m(perm[0], perm[2]);
          const double e3 = d_bc - model_distance_m(perm[1], perm[2]);
          if (std::abs(e1) > tol || std::abs(e2) > tol || std::abs(e3) > tol) continue;
          const double cost = e1 * e1 + e2 * e2 + e3 * e3;
          if (cost >= best_cost) continue;
          best_cost = cost;
          best = MarkerAssignment{};
          const std::array<std::size_t, 3> chosen = {a, b, c};
          for (std::size_t k = 0; k < 3; ++k) {
            best.left[perm[k]] = pairs[chosen[k]].left;
            best.right[perm[k]] = pairs[chosen[k]].right;
          }
        }
      }
    }
  }
  return std::isfinite(best_cost);
}

bool MarkerIdentifier::name_two(const std::vector<PairCandidate>& pairs, Timestamp stamp,
                                MarkerAssignment& best) const {
  // Their distance names the pair (tip–middle, middle–tail or tip–tail); which is which comes
  // only from continuity with the last 3D positions, so without a recent memory the frame
  // yields no identities rather than a guess.
  const double tol = distance_tolerance_m_;
  const auto memory_cost = [&](std::size_t id, const Vector3& p, bool& usable) {
    if (!recent(id, stamp)) return 0.0;
    const double d = (p - memory_[id].p_E).norm();
    if (d > memory_gate_m_) {
      usable = false;
      return 0.0;
    }
    const double s = d / memory_gate_m_;
    return s * s;
  };
  double best_cost = std::numeric_limits<double>::infinity();
  const std::size_t n = pairs.size();
  for (std::size_t a = 0; a < n; ++a) {
    for (std::size_t b = a + 1; b < n; ++b) {
      if (pairs[a].left == pairs[b].left || pairs[a].right == pairs[b].right) continue;
      const double d = (pairs[a].p_E - pairs[b].p_E).norm();
      for (std::size_t u = 0; u < kMarkerCount; ++u) {
        for (std::size_t v = 0; v < kMarkerCount; ++v) {
          if (u == v) continue;
          const double e = d - model_distance_m(u, v);
          if (std::abs(e) > tol) continue;
          if (!recent(u, stamp) && !recent(v, stamp)) continue;
          bool usable = true;
          const double cost = (e / tol) * (e / tol) + memory_cost(u, pairs[a].p_E, usable) +
                              memory_cost(v, pairs[b].p_E, usable);
          if (!usable || cost >= best_cost) continue;
          best_cost = cost;
          best = MarkerAssignment{};
          best.left[u] = pairs[a].left;
          best.right[u] = pairs[a].right;
          best.left[v] = pairs[b].left;
          best.right[v] = pairs[b].right;
        }
      }
    }
  }
  return std::isfinite(best_cost);
}

bool MarkerIdentifier::name_one(const std::vector<PairCandidate>& pairs, Timestamp stamp,
                                MarkerAssignment& best) const {
  // Named only by a recent memory that it is clearly closest to (within half the memory gate,
  // and nearer by half the smallest marker spacing than to any other recent memory), so that a
  // lone visible band keeps its name while the instrument hides the other two, but a stray
  // green blob is never named.
  double min_spacing = std::numeric_limits<double>::infinity();
  for (std::size_t u = 0; u < kMarkerCount; ++u) {
    for (std::size_t v = u + 1; v < kMarkerCount; ++v) {
      min_spacing = std::min(min_spacing, model_distance_m(u, v));
    }
  }
  double best_d = std::numeric_limits<double>::infinity();
  for (const PairCandidate& p : pairs) {
    std::array<double, kMarkerCount> d{};
    d.fill(std::numeric_limits<double>::infinity());
    for (std::size_t u = 0; u < kMarkerCount; ++u) {
      if (recent(u, stamp)) d[u] = (p.p_E - memory_[u].p_E).norm();
    }
    const auto nearest = static_cast<std::size_t>(std::min_element(d.begin(), d.end()) - d.begin());
    double second = std::numeric_limits<double>::infinity();
    for (std::size_t u = 0; u < kMarkerCount; ++u) {
      if (u != nearest) second = std::min(second, d[u]);
    }
    if (d[nearest] > 0.5 * memory_gate_m_ || second < d[nearest] + 0.5 * min_spacing ||
        d[nearest] >= best_d) {
      continue;
    }
    best_d = d[nearest];
    best = MarkerAssignment{};
    best.left[nearest] = p.left;
    best.right[nearest] = p.right;
  }
  return std::isfinite(best_d);
}

}  // namespace needlepick
