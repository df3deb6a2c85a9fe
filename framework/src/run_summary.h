// The table `navlab run` prints at its end: per group of trials, how well the
// agents did, read back from the run folder.
//
//   <run>/trials.csv, <run>/<trial>/{status.toml, resolved.toml, episodes.csv}
//     --SummarizeRun--> RunSummary --FormatRunSummary--> aligned plain text
//
// A group is the trials of one variant (or, in a file without [[variant]],
// one agent plugin) and one value of every sweep key but the platform's:
// trials that differ only in their seed and their platform are pooled. The
// platform key is the one sweep key whose name contains "platform"
// (env.platform_polar, env.platform_seed, ...); with several such keys none
// is pooled (navlab report then needs --platform-key). The Python report
// (navlab report, docs/report.md) groups alike.
//
// Per trial, from its complete outputs only:
//   success, latency: the mean over the last `last_episodes` episodes of the
//     trial's last learning phase (a [[phase]] without learn = false or
//     greedy = true; a file without [[phase]] has one, "main");
//   target quadrant: the mean target_quadrant_share over every episode of the
//     trial's last phase that does not learn (a probe), if it has one.
// Per group: the mean over its complete trials and the half-width of the
// 95% Student t interval of that mean (none for a single trial).
#ifndef NAVLAB_SRC_RUN_SUMMARY_H_
#define NAVLAB_SRC_RUN_SUMMARY_H_

#include <cmath>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "navlab/export.h"

namespace navlab {

// The 0.975 quantile of Student's t distribution with `degrees_of_freedom`
// (>= 1): the factor of a two-sided 95% interval.
NAVLAB_API double StudentT975(int degrees_of_freedom);

struct MeanInterval {
  int n = 0;
  double mean = NAN;
  // t_{0.975, n-1} * s / sqrt(n), s the sample standard deviation; NaN when
  // n < 2.
  double half_width = NAN;
};

// The mean of `values` with its 95% Student t interval.
NAVLAB_API MeanInterval MeanWithInterval(std::span<const double> values);

// The sweep keys whose name contains "platform", in order: the platform key
// when there is one of them.
NAVLAB_API std::vector<std::string> PlatformKeys(
    const std::vector<std::string>& sweep_keys);

struct SummaryGroup {
  std::vector<std::string> labels;  // one per RunSummary::label_columns
  int trials = 0;                   // in trials.csv
  int complete = 0;                 // of them, complete
  MeanInterval success;             // fraction of episodes, 0..1
  MeanInterval latency;             // steps
  MeanInterval probe_share;         // target_quadrant_share, 0..1
};

struct RunSummary {
  // "variant" (or "agent" in a file without variants), then the sweep keys
  // that split groups, as trials.csv names them.
  std::vector<std::string> label_columns;
  std::string platform_key;  // pooled with the seeds; "" when none is
  // Several sweep keys name a platform: none is pooled.
  std::vector<std::string> platform_candidates;
  std::vector<SummaryGroup> groups;  // in trials.csv order
  int trials = 0, complete = 0, partial = 0, failed = 0, not_started = 0;
  int last_episodes = 100;
  // The distinct names of the phases the values come from, in order of
  // first use (usually one each; empty when no trial has such a phase).
  std::vector<std::string> learning_phases;
  std::vector<std::string> probe_phases;
};

// Reads the run folder `run_dir` (trials.csv; each complete trial's
// resolved.toml and episodes.csv). Throws Error (naming the file) when
// trials.csv or a complete trial's files cannot be read.
NAVLAB_API RunSummary SummarizeRun(const std::filesystem::path& run_dir,
                                   int last_episodes = 100);

// The summary as aligned plain text: a header saying how many trials are
// complete (and how many are missing, and why) and where the values come
// from, then one row per group. Every line ends with '\n'; ASCII only.
NAVLAB_API std::string FormatRunSummary(const RunSummary& summary);

}  // namespace navlab

#endif  // NAVLAB_SRC_RUN_SUMMARY_H_
