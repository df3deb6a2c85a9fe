// The navlab host: everything happens in the framework (framework/src/cli.cc).
#include <iostream>

#include "cli.h"

int main(int argc, char** argv) {
  return navlab::RunCli(std::vector<std::string>(argv + 1, argv + argc),
                        std::cout, std::cerr);
}
