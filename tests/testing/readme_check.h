// A plugin README's parameter table and preset listing against the declared
// ones: every row `navlab describe NAME --markdown` prints, and the presets
// block `navlab describe NAME` prints, must appear in the README verbatim
// (a README may split the table, repeating its header). A failure prints
// the expected text.
#ifndef NAVLAB_TESTS_TESTING_README_CHECK_H_
#define NAVLAB_TESTS_TESTING_README_CHECK_H_

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>

#include "cli.h"
#include "testing/cli_testing.h"
#include "navlab/plugin.h"

namespace navlab::test_support {

inline void ExpectReadmeDescribes(const std::string& readme_path,
                                  const PluginDescriptor& descriptor) {
  ASSERT_TRUE(std::ifstream(readme_path)) << readme_path;
  const std::string readme = "\n" + ReadFile(readme_path);
  for (const std::string& line : ParamTableMarkdown(descriptor.params)) {
    EXPECT_NE(readme.find("\n" + line + "\n"), std::string::npos)
        << readme_path << ": missing or stale (`navlab describe " << descriptor.name
        << " --markdown` prints it):\n"
        << line;
  }
  const std::string described = DescribePlugin(descriptor);
  const size_t presets = described.find("\npresets (");
  if (presets == std::string::npos) return;
  // up to what follows the presets (the internals an agent records)
  const size_t end = described.find("\nrecords (", presets + 1);
  const std::string block =
      described.substr(presets + 1, end == std::string::npos ? end : end - presets - 1);
  EXPECT_NE(readme.find(block), std::string::npos)
      << readme_path << ": missing or stale (`navlab describe " << descriptor.name
      << "` prints it):\n"
      << block;
}

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_README_CHECK_H_
