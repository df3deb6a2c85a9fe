// The `navlab` command line. The host's main() only calls RunCli.
#ifndef NAVLAB_SRC_CLI_H_
#define NAVLAB_SRC_CLI_H_

#include <ostream>
#include <string>
#include <vector>

#include "navlab/plugin.h"

namespace navlab {

// Runs one command (args excludes the program name) and returns the process
// exit code: 0 success, 1 a runtime failure, 2 bad input (usage, experiment
// file, parameter). Normal output goes to `out`, messages to `err`.
NAVLAB_API int RunCli(const std::vector<std::string>& args, std::ostream& out,
           std::ostream& err);

// What `navlab describe` prints for a plugin.
NAVLAB_API std::string DescribePlugin(const PluginDescriptor& descriptor);

// The lines of the Markdown parameter table of a plugin README (header,
// separator, one row per parameter, a per-phase column when any parameter
// is per-phase): what `navlab describe NAME --markdown` prints.
NAVLAB_API std::vector<std::string> ParamTableMarkdown(const std::vector<ParamSpec>& params);

}  // namespace navlab

#endif  // NAVLAB_SRC_CLI_H_
