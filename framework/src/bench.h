// `navlab bench`: throughput benchmarks of the plugins, one core.
#ifndef NAVLAB_SRC_BENCH_H_
#define NAVLAB_SRC_BENCH_H_

#include <string>
#include <vector>

#include "navlab/export.h"
#include "registry.h"

namespace navlab {

struct BenchResult {
  std::string name;     // "env circular_mwm + sightlines_normalized"
  std::string unit;     // "steps/s"
  double rate = 0.0;    // units per second
  double ns_per_op = 0.0;
  int64_t ops = 0;
};

// Environment (+ encoder) steps per second for every environment plugin,
// raw and with every encoder plugin, over about `seconds` each, uniformly
// random actions. Other benchmarks (agents' training steps) join this list.
NAVLAB_API std::vector<BenchResult> RunBenchmarks(const Registry& registry,
                                                  double seconds);

NAVLAB_API std::string BenchTable(const std::vector<BenchResult>& results);
NAVLAB_API std::string BenchJson(const std::vector<BenchResult>& results);

}  // namespace navlab

#endif  // NAVLAB_SRC_BENCH_H_
