// needlepick: one binary, one JSON object on stdout per subcommand.
#include <string>
#include <vector>

#include "app/bench_command.h"
#include "app/calibrate_command.h"
#include "app/cli.h"
#include "app/evaluate_command.h"
#include "app/kinematics_command.h"
#include "app/render_command.h"
#include "app/run_command.h"
#include "app/track_command.h"

int main(int argc, char** argv) {
  using namespace needlepick::app;
  std::vector<Subcommand> commands;
  for (auto&& group :
       {run_commands(), kinematics_commands(), calibrate_commands(), bench_commands(),
        evaluate_commands(), track_commands(), render_commands()}) {
    commands.insert(commands.end(), group.begin(), group.end());
  }
  const std::vector<std::string> args(argv + 1, argv + argc);
  return dispatch(commands, args);
}
