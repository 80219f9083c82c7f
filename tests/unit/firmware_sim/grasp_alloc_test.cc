// The contact model's per-tick path (fingers pushing the needle) makes no heap allocation. Its
// own executable: the allocation counter replaces the global operator new.
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <memory>

#include "firmware_sim/world/grasp_model.h"
#include "firmware_sim/world/scene_config.h"
#include "scene_test_support.h"
#include "support/allocation_counter.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using needlepick::sim_world::testing::square_grasp_X_TN;

TEST_CASE("The per-tick contact path makes no heap allocation",
          "[firmware_sim][grasp][contact][alloc]") {
  const Needle needle;
  const JawConfig jaw;
  GraspModel model(needle, jaw);
  model.set_anchor(needle_anchor(AssistantGrasperConfig{}, needle));
  Pose X_TN_rest = square_grasp_X_TN(needle, 0.62 * needle.arc_length(), 0.005);
  X_TN_rest.pretranslate(Vector3(0.0, 0.0050, 0.0));
  const Pose X_WN = Pose::Identity();
  const auto jaws_at = [&](int k) {
    Pose X_WT = X_WN * X_TN_rest.inverse();
    X_WT.translate(Vector3(0.0, 2e-5 * (k % 100), 0.0));
    return X_WT;
  };
  Timestamp t{0};
  for (int k = 0; k < 10; ++k) {  // warm-up
    t += std::chrono::milliseconds(1);
    (void)model.update(t, jaws_at(k), 0.9, X_WN);
  }
  const std::size_t probe = needlepick::testing::allocation_count();
  auto boxed = std::make_unique<double>(1.0);
  REQUIRE(needlepick::testing::allocation_count() == probe + 1);
  double checksum = *boxed;
  const std::size_t before = needlepick::testing::allocation_count();
  for (int k = 10; k < 300; ++k) {
    t += std::chrono::milliseconds(1);
    const bool event = model.update(t, jaws_at(k), 0.9, X_WN).has_value();
    checksum += model.X_WN().translation().x() + (event ? 1.0 : 0.0);
  }
  CHECK(needlepick::testing::allocation_count() - before == 0);
  CHECK(model.push_ticks() > 100);  // the loop did push
  CHECK(std::isfinite(checksum));
}
