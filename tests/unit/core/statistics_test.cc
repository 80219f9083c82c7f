// core/statistics.h: numpy's default percentile, the mean, and the box summary built on them.
#include "core/statistics.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <vector>

namespace needlepick {

TEST_CASE("percentile interpolates between closest ranks as numpy does", "[core][statistics]") {
  const std::vector<double> v = {4.0, 1.0, 3.0, 2.0};
  CHECK(percentile(v, 0.0) == 1.0);
  CHECK(percentile(v, 1.0) == 4.0);
  CHECK(percentile(v, 0.5) == Approx(2.5));
  CHECK(percentile(v, 0.25) == Approx(1.75));  // numpy.percentile([1,2,3,4], 25)
  CHECK(percentile(v, 0.95) == Approx(3.85));
  CHECK(percentile({7.0}, 0.3) == 7.0);
  CHECK(std::isnan(percentile({}, 0.5)));
  CHECK(mean_of(v) == Approx(2.5));
  CHECK(std::isnan(mean_of({})));
}

TEST_CASE("box_summary gives the box plot's numbers, or nothing without samples",
          "[core][statistics]") {
  CHECK_FALSE(box_summary({}).has_value());
  const auto box = box_summary({5.0, -1.0, 3.0, 1.0, 2.0});
  REQUIRE(box.has_value());
  CHECK(box->min == -1.0);
  CHECK(box->max == 5.0);
  CHECK(box->median == 2.0);
  CHECK(box->p25 == 1.0);
  CHECK(box->p75 == 3.0);
  CHECK(box->mean == Approx(2.0));
  CHECK(box->count == 5);
  // The ends are the samples' own, as percentile's 0 and 1.
  const std::vector<double> v = {0.1, 0.7, 0.3};
  CHECK(box_summary(v)->min == percentile(v, 0.0));
  CHECK(box_summary(v)->max == percentile(v, 1.0));
}

}  // namespace needlepick
