// `navlab slurm`: an experiment's trials as a SLURM job array.
//
// The command writes one bash script that sbatch runs as a job array: task K
// of N runs `navlab run FILE --out DIR --shard K/N --resume`. SLURM sends the
// batch shell SIGUSR1 120 s before the time limit; the script passes it on to
// navlab as SIGTERM, navlab saves the trial states and exits with code 75
// ("stopped, resumable"), and the task requeues itself and resumes where it
// stopped. When SLURM stops a task itself (scancel, preemption, scontrol
// requeue), navlab gets SIGTERM directly and saves; a task SLURM requeues
// resumes.
// Run outside a job (`bash SCRIPT`, or `navlab slurm --submit`), the script
// submits the array and a check job that runs `navlab status DIR` once every
// task has ended. docs/cluster.md describes the workflow.
#ifndef NAVLAB_SRC_SLURM_H_
#define NAVLAB_SRC_SLURM_H_

#include <cstddef>
#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "navlab/export.h"
#include "registry.h"

namespace navlab {

// A line of every script `navlab slurm` writes. A file holding it may be
// replaced by `navlab slurm`; any other file is left alone.
inline constexpr const char* kSlurmScriptMarker =
    "# navlab-slurm-script: written by `navlab slurm`, which may replace this "
    "file (and no file without this line).";

// What `navlab slurm` was asked for. Paths may be relative (to the working
// folder); the script holds them absolute.
struct SlurmOptions {
  std::filesystem::path file;     // the experiment file
  std::vector<std::string> sets;  // --set KEY=VALUE, forwarded verbatim
  std::filesystem::path output;   // the run folder; "" : as `navlab run`
  std::filesystem::path script;   // "" : <output>.slurm.sh, beside it
  std::string partition;          // "" : the cluster's default, as below
  std::string time;               // time limit of a task, sbatch's formats
  std::string mem;                // memory of a task: 4000, 16G, ...
  std::string account;
  int cpus = 1;       // cores of a task
  int array_max = 0;  // tasks running at once; 0: no limit
  int shards = 0;     // tasks; 0: one per trial
  bool submit = false;
  // The navlab binary the tasks run (absolute) and the --plugin-path
  // folders they get; the command fills them in from the running process.
  std::filesystem::path navlab;
  std::vector<std::filesystem::path> plugin_dirs;
};

// What the script is made from, every path absolute.
struct SlurmJob {
  std::string name;  // the experiment's name
  size_t trials = 0;
  std::filesystem::path file;
  std::filesystem::path output;
  SlurmOptions options;  // shards resolved (1..trials)
};

// Checks the options that do not need the experiment (time, memory, cores,
// names); throws UsageError (exit code 2) with a hint.
NAVLAB_API void CheckSlurmOptions(const SlurmOptions& options);

// The script's text. Throws UsageError for a path that sbatch's #SBATCH
// lines cannot carry (a newline or a backslash in the output folder).
NAVLAB_API std::string SlurmScript(const SlurmJob& job);

// Writes `text` to `path` atomically and makes it executable. An existing
// file is replaced only if it holds kSlurmScriptMarker; anything else (a
// folder, a FIFO, a file navlab did not write) is refused with UsageError.
NAVLAB_API void WriteSlurmScript(const std::filesystem::path& path,
                                 const std::string& text);

// Runs `bash SCRIPT submit` (the script submits the array and the check job
// with sbatch) and returns what it printed. Throws Error (exit code 1) when
// it fails.
NAVLAB_API std::string SubmitSlurmScript(const std::filesystem::path& script);

// The command: loads and checks the experiment as `navlab validate` does,
// writes the script (and the log folder <output>/.navlab/slurm), submits it
// with options.submit, and reports on `out`.
NAVLAB_API int RunSlurmCommand(Registry& registry, SlurmOptions options,
                               std::ostream& out);

}  // namespace navlab

#endif  // NAVLAB_SRC_SLURM_H_
