// `needlepick track`: perception alone, offline, on recorded images — for
// a user who wants to check the tracker on their own endoscope before the robot moves.
#pragma once

#include <vector>

#include "app/cli.h"

namespace needlepick::app {

std::vector<Subcommand> track_commands();

}  // namespace needlepick::app
