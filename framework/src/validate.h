// The checks of an experiment before anything runs, shared by `navlab
// validate` and `navlab run`: every trial against the plugins, the objects
// of each distinct configuration, and the output folder.
//
// Building a trial's objects is what costs (a transformer agent: tens of
// milliseconds), and trials that differ only in their seed build the same
// objects; so objects are built once per distinct resolved configuration
// (env, encoders and agent with every parameter, each phase's env; the seed
// left out), with the first trial that has it. A bad value anywhere is still
// found before anything is written, at a cost that does not grow with the
// seeds. Checks that depend on the seed alone are not repeated per seed.
#ifndef NAVLAB_SRC_VALIDATE_H_
#define NAVLAB_SRC_VALIDATE_H_

#include <filesystem>
#include <vector>

#include "config.h"
#include "registry.h"
#include "runner.h"

namespace navlab {

// `navlab validate`: resolves one trial per group of `experiment` (the
// trials of a group differ only in seed and id, and resolving does not
// depend on either) and builds the objects of each distinct configuration.
// Works on an experiment loaded without expanding its trials. A ConfigError
// names the trial (variant, sweep point, id) when there is more than one,
// and a cross-check of several parameters at defaults is located at the
// value that made the difference (a swept value, else the plugin's name).
NAVLAB_API void ValidateTrials(const Registry& registry,
                               const Experiment& experiment);

// `navlab run`: resolves every trial of experiment.trials, in order, and
// builds the objects of each distinct configuration once. Errors as above.
NAVLAB_API std::vector<ResolvedTrial> ResolveTrials(
    const Registry& registry, const Experiment& experiment);

// What the trial folders need of `out`, the experiment's output folder:
// the nearest existing folder on its path is a folder this process may
// write into (access(2): permissions and read-only mounts), every folder
// name still to be made fits the file system's NAME_MAX, and every trial
// folder, with kTrialFileReserve bytes for the files in it, fits PATH_MAX
// (both asked of that nearest folder with pathconf). `from_option`: `out`
// was given as --out (a UsageError then), else it comes from the file (a
// ConfigError at [experiment].output, or at the variant whose name is too
// long).
// The output folder of `navlab run`: `out_dir` (--out) if given, else
// [experiment].output, else runs/<name>.
NAVLAB_API std::filesystem::path OutputFolder(const Experiment& experiment,
                                              const std::string& out_dir);

NAVLAB_API void CheckOutputFolder(const Experiment& experiment,
                                  const std::filesystem::path& out,
                                  bool from_option);

// The longest relative path navlab or an agent writes below a trial folder
// ("checkpoints/.episode_000000.tmp/.model.safetensors.<pid>.<n>.tmp" is
// about 80), with room to spare.
inline constexpr size_t kTrialFileReserve = 256;

}  // namespace navlab

#endif  // NAVLAB_SRC_VALIDATE_H_
