// Greedy evaluation of a trained trial: `navlab eval`.
//
//   <trial>/resolved.toml (+ --set) --LoadExperiment, ResolveTrial-->
//   TrialObjects --Agent::Load(checkpoint), SetMode(kEval)--> N RunEpisode
//   calls --> <output>/{eval.toml, episodes.csv, trace.csv[, attention.csv,
//   hidden.csv]}
//
// The trial objects are built exactly as the runner builds them, from the
// trial seed, so the platform is the training one; only the episode starts
// differ: eval episode k resets with DeriveSeed(seed, "eval.episode", k),
// `seed` being the trial seed unless EvalOptions::seed says otherwise.
//
// trace.csv has one row per action (per Step call):
//
//   episode,step,x,y,heading,action,reward[,q_<action>...],obs_<element>...
//
// Row (episode e, step t), t from 0, is the agent's t-th decision: x, y,
// heading are the pose it was taken in (the state before the step, which is
// the pose of trajectories.csv's row with step t), `action` is a_t, `reward`
// r_{t+1} (what the step earned), q_<action name> the agent's
// ActionValues() right after it chose a_t, and obs_<element name> the
// encoded observation o_t it chose from. Each episode ends with one more row,
// step n, holding its final pose with action -1, reward 0 and the q and obs
// fields empty. The q columns are left out when
// the agent returns no action values at the first step; names come from the
// environment's action names and the encoder chain's output elements,
// repeats made unique with a suffix ("_2", "_3", ...). Floats are written
// with the shortest text that reads back to the same value.
//
// With --attention (EvalOptions::attention), attention.csv has one row per
// step, layer, head and key, from what the agent's Act reported
// (navlab/internals.h):
//
//   episode,step,layer,head,key_step,lag,weight
//
// `step` is trace.csv's (the decision), layer and head count from 0, and the
// n keys of the acting query, oldest first, have lag n-1 .. 0 (0: the
// current observation) and key_step = step - lag (negative for observations
// from before the episode, when the agent's context crosses episode
// starts); rows are ordered by layer, head, key_step. With --hidden,
// hidden.csv has one row per step: episode,step,h0,...,h<H-1>, the state
// the agent reported. Neither has a row for an episode's final pose.
// Recording changes no result: episodes.csv and trace.csv are the same
// bytes with and without it.
#ifndef NAVLAB_SRC_EVAL_H_
#define NAVLAB_SRC_EVAL_H_

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "navlab/export.h"
#include "registry.h"

namespace navlab {

struct EvalOptions {
  std::filesystem::path trial_dir;  // holds resolved.toml
  std::vector<std::string> sets;    // --set KEY=VALUE, as for `navlab run`
  int64_t episodes = 100;
  std::string phase;  // the [[phase]] whose environment runs; "": the first
  std::filesystem::path
      checkpoint;                // the folder the agent loads; "" -> trial_dir
  std::filesystem::path output;  // "" -> trial_dir/eval
  std::optional<uint64_t>
      seed;  // base of the episode seeds; default: trial seed
  bool overwrite = false;
  // Also write attention.csv / hidden.csv (see above); refused unless the
  // agent's plugin declares the kind (PluginDescriptor::records).
  bool attention = false;
  bool hidden = false;
};

struct EvalSummary {
  std::filesystem::path output;
  int episodes = 0;
  int successes = 0;
  double mean_steps = 0.0;
};

// Checks everything (the trial folder, its resolved.toml with the overrides,
// the plugins, which it loads into `registry`, the checkpoint folder, the
// agent's Load, that the agent records what --attention and --hidden ask
// for) before it writes anything, then prepares the output folder
// under the runner's rules (an existing one is replaced only with `overwrite`,
// and only if it holds eval.toml), writes eval.toml, runs the episodes and
// writes trace.csv (attention.csv, hidden.csv) and episodes.csv, each
// atomically. Bad input throws ConfigError or UsageError (exit code 2) naming
// the file, key or option: among it a checkpoint folder holding a FIFO, device
// or socket (which the agent's Load could block on) and a model file the
// agent's Load refuses (see DqnAgent::Load: checksum, tensor set, shapes,
// finite values, metadata).
NAVLAB_API EvalSummary RunEval(Registry& registry, const EvalOptions& options);

// `names` with repeats made unique: the first keeps its name, later ones get
// "_2", "_3", ... (skipping names already taken).
NAVLAB_API std::vector<std::string> UniqueNames(std::vector<std::string> names);

}  // namespace navlab

#endif  // NAVLAB_SRC_EVAL_H_
