// `needlepick bench …`: benchmarks that report figures as one JSON object (docs/tracking.md:
// `bench tracking`, our marker tracker against OpenCV's CSRT and KCF on the same frames).
#pragma once

#include <vector>

#include "app/cli.h"

namespace needlepick::app {

std::vector<Subcommand> bench_commands();

}  // namespace needlepick::app
