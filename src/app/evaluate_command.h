// `needlepick evaluate`: the paper's protocol in lock-step simulation.
#pragma once

#include <vector>

#include "app/cli.h"

namespace needlepick::app {

std::vector<Subcommand> evaluate_commands();

}  // namespace needlepick::app
