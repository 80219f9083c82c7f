// `needlepick run`: until the real-time pipeline exists (issue 7) it validates the system
// configuration and runs a kinematics demo, then exits 0.
#pragma once

#include <vector>

#include "app/cli.h"

namespace needlepick::app {

std::vector<Subcommand> run_commands();

}  // namespace needlepick::app
