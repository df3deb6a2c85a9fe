// The host's command line in-process, and a file's bytes: what the tests of
// the commands (run, eval, report, slurm, export, bench, ...) share.
#ifndef NAVLAB_TESTS_TESTING_CLI_TESTING_H_
#define NAVLAB_TESTS_TESTING_CLI_TESTING_H_

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"

namespace navlab::test_support {

// What `navlab ARGS...` exited with and printed.
struct CliResult {
  int code;
  std::string out;
  std::string err;
};

// Runs `navlab ARGS...` in this process (RunCli), capturing both streams.
inline CliResult Cli(std::vector<std::string> args) {
  std::ostringstream out, err;
  const int code = RunCli(args, out, err);
  return {code, out.str(), err.str()};
}

// The whole content of file `p`; empty if it cannot be read.
inline std::string ReadFile(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_CLI_TESTING_H_
