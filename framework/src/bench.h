// `navlab bench`: speed benchmarks of the plugins, one core.
//
// Three phases:
//   env    environment (+ encoder) steps per second, every env plugin alone
//          and with every encoder plugin;
//   train  one training step of a learning agent: with train_every = 1 each
//          Observe after the replay pre-fill runs exactly one update (online
//          forward + backward + Adam + target forward), so the time of one
//          Observe is the time of one training step;
//   act    one greedy Act (Mode::kEval).
// The agents are driven through the Agent interface only, on a synthetic
// observation stream; the FLOP counts are those of the PyTorch peer
// (../shared/bench/dtqn_torch.py), so that GFLOP/s and time ratios compare.
#ifndef NAVLAB_SRC_BENCH_H_
#define NAVLAB_SRC_BENCH_H_

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "navlab/export.h"
#include "registry.h"

namespace navlab {

struct BenchResult {
  // "env circular_mwm + sightlines_normalized", "train dtqn B=64 L=45",
  // "act dtqn L=45", "act drqn carried".
  std::string name;
  std::string phase;  // "env", "train" or "act"

  // env: throughput.
  std::string unit;   // "steps/s"
  double rate = 0.0;  // units per second
  double ns_per_op = 0.0;
  int64_t ops = 0;

  // train and act: time per step over `reps` timed steps.
  std::string plugin;  // the agent plugin, "dtqn"
  std::string model;   // the peer's name for the network, "dtqn" or "gru"
  int batch = 0;       // B (1 when acting)
  int length = 0;      // L (1 for a single step of a carried state)
  double median_ms = 0.0;
  double min_ms = 0.0;
  double mean_ms = 0.0;
  int reps = 0;
  int64_t flops = 0;  // per step, the peer's count; 0 if unknown
};

struct BenchOptions {
  // Phases to run, among "peak", "env", "train", "act"; empty: all.
  std::vector<std::string> phases;
  // Only benchmarks whose name contains this text; empty: all.
  std::string filter;
  // env: time per benchmark, in seconds.
  double seconds = 1.0;
  // train and act: the context lengths L and the training batch size B.
  std::vector<int> lengths = {5, 45, 75};
  int batch_size = 64;
  // Timed and untimed (warm-up) steps per training benchmark; the acting
  // benchmarks take 10 times as many of each (they are much shorter).
  int reps = 30;
  int warmup = 5;
  // The agents' `precision` parameter: "fp32" or "bf16" (navlab/nn/gemm.h).
  std::string precision = "fp32";
  // The agents' AgentContext::num_threads (the DQN agents run the target
  // network's forward pass and the weight gradients on a helper thread);
  // 1: everything on one.
  int threads = 1;
  // Called after each benchmark, e.g. to print progress; may be empty.
  std::function<void(const BenchResult&)> progress;
};

// The phases BenchOptions::phases accepts.
NAVLAB_API const std::vector<std::string>& BenchPhases();

// The agent plugins the train and act phases time, in order; plugins that
// are not loaded are skipped.
NAVLAB_API const std::vector<std::string>& BenchAgents();

// Runs the selected benchmarks, one thread. Agent benchmarks run with the
// agent's "paper-code" preset, batch_size B, context_length L, train_every
// 1, a short pre-fill (min_replay = max(300, 2 L)) and no target copy while
// timing. Errors from a plugin (e.g. a parameter it does not declare)
// propagate.
NAVLAB_API std::vector<BenchResult> RunBenchmarks(const Registry& registry,
                                                  const BenchOptions& options);

// Where the numbers come from: the CPU (model name from /proc/cpuinfo), the
// number of CPUs and the build (compiler, optimisation, SIMD).
struct BenchMachine {
  std::string cpu;
  int cpus = 0;          // std::thread::hardware_concurrency()
  int cpus_allowed = 0;  // CPUs this process may run on
  std::string compiler;
  std::string build_type;  // CMAKE_BUILD_TYPE if known, else inferred
  std::string flags;       // what the compiler macros reveal
  std::string eigen;       // version and SIMD instruction sets in use
  std::string gemm;        // the GEMM backend of the networks (navlab/nn/gemm.h)
};
NAVLAB_API BenchMachine DescribeMachine();

// A table for people (machine and build first) and JSON for scripts:
//   {"machine": {...}, "build": {...}, "threads": 1, "results": [...]}
// env records keep name, phase, unit, rate, ns_per_op, ops; train and act
// records carry name, phase, plugin, model, B, L, median_ms, min_ms,
// mean_ms, reps, flops, gflops, as the peer's records do.
NAVLAB_API std::string BenchTable(const std::vector<BenchResult>& results,
                                  const BenchMachine& machine);
NAVLAB_API std::string BenchJson(const std::vector<BenchResult>& results,
                                 const BenchMachine& machine);

}  // namespace navlab

#endif  // NAVLAB_SRC_BENCH_H_
