// `needlepick calibrate …`: registration of the robot to the workspace.
#pragma once

#include <vector>

#include "app/cli.h"

namespace needlepick::app {

std::vector<Subcommand> calibrate_commands();

}  // namespace needlepick::app
