// `needlepick kinematics fk|ik`.
#pragma once

#include <vector>

#include "app/cli.h"

namespace needlepick::app {

std::vector<Subcommand> kinematics_commands();

}  // namespace needlepick::app
