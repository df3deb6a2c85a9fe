#include "slurm.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <fstream>
#include <optional>

#include "config.h"
#include "navlab/error.h"
#include "navlab/io.h"
#include "run_folder.h"
#include "runner.h"
#include "validate.h"

extern char** environ;

namespace navlab {

namespace fs = std::filesystem;

namespace {

// SLURM warns a task this long before its time limit (--signal=B:USR1@120);
// navlab saves its state at the next episode boundary.
constexpr int kSignalLeadSeconds = 120;
// The shortest --time: the warning, SLURM's up to 60 s of slack in sending
// it, and some work.
constexpr int64_t kMinTimeSeconds = 5 * 60;

// The script after its generated head: the same for every experiment, so it
// is plain bash with no substitution.
constexpr const char* kScriptBody = R"BODY(
# Two ways a task is stopped. Before its time limit SLURM sends USR1 to this
# shell only (--signal=B:USR1@...): the shell passes it on to navlab as TERM,
# navlab saves its state and exits 75, and the task requeues itself. Otherwise
# SLURM sends TERM to every process of the task (scancel, preemption,
# scontrol requeue, the time limit itself): navlab has it too, saves its state
# and exits 75, and SLURM decides whether the task runs again; the shell only
# stays until navlab has exited. bash runs no trap while a foreground child
# runs, so navlab runs in the background; the shell polls it rather than
# `wait`ing, as a wait that a trap interrupts can lose the exit code of a
# child that exits meanwhile.
run_task() {
  if [ ! -x "$navlab" ]; then
    echo "navlab slurm: $navlab is missing on $(hostname); the nodes need" \
         "this navlab build, at this path (a shared file system)" >&2
    exit 2
  fi
  local task=$SLURM_ARRAY_TASK_ID
  if [ "$task" -lt 1 ] || [ "$task" -gt "$shards" ]; then
    echo "navlab slurm: array task $task is not one of 1-$shards" >&2
    exit 2
  fi
  # this shard's trials, and the task's cores shared out among them
  local cpus=${SLURM_CPUS_PER_TASK:-1}
  local mine=$(( (trials - task) / shards + 1 ))
  local jobs=$(( cpus < mine ? cpus : mine ))
  echo "navlab slurm: task $task of $shards (job ${SLURM_ARRAY_JOB_ID}_$task," \
       "start $(( ${SLURM_RESTART_COUNT:-0} + 1 ))) on $(hostname)," \
       "$(date '+%F %T'): $mine trial(s) on $cpus core(s)"
  "$navlab" "${plugin_path[@]}" run "$file" --out "$out" \
    --shard "$task/$shards" --resume --jobs "$jobs" \
    --threads "$(( cpus / jobs ))" "${sets[@]}" &
  child=$!
  warned=
  trap 'warned=1; kill -TERM "$child" 2>/dev/null' USR1
  trap ':' TERM INT
  while kill -0 "$child" 2>/dev/null; do sleep 1; done
  wait "$child"
  local rc=$?
  trap - USR1 TERM INT
  case $rc in
    0)
      echo "navlab slurm: task $task done, $(date '+%F %T')" ;;
    75)
      echo "navlab slurm: navlab saved its state and stopped (exit 75)," \
           "$(date '+%F %T')"
      if [ -n "$warned" ]; then
        # the time limit is near: back into the queue, to resume (a
        # requeued task keeps its array index and its log)
        echo "navlab slurm: requeueing ${SLURM_ARRAY_JOB_ID}_$task"
        scontrol requeue "${SLURM_ARRAY_JOB_ID}_$task" ||
          echo "navlab slurm: the requeue failed; rerun the task:" \
               "sbatch --array=$task '$script'" >&2
      else
        echo "navlab slurm: SLURM stopped the task; if it does not requeue" \
             "it, rerun it (it resumes): sbatch --array=$task '$script'"
      fi ;;
    *)
      echo "navlab slurm: navlab run failed (exit $rc); once the cause is" \
           "fixed, rerun the task (its finished trials are kept):" \
           "sbatch --array=$task '$script'" >&2 ;;
  esac
  exit "$rc"
}

# The array, then a job that checks the run folder once every task has ended
# (afterany: also after failed tasks, which it reports).
submit() {
  if ! command -v sbatch >/dev/null; then
    echo "navlab slurm: sbatch not found; submit from a machine of the" \
         "SLURM cluster" >&2
    exit 127
  fi
  mkdir -p "$logs" || exit 1
  local array check
  array=$(sbatch --parsable "$0") || exit 1
  array=${array%%;*}
  echo "submitted the job array $array ($shards task(s)): squeue -j $array"
  check=$(sbatch --parsable --array=0 --dependency="afterany:$array" \
            --job-name="navlab-$name-check" --cpus-per-task=1 --time=30 \
            --no-requeue --output="${logs//%/%%}/check_%A.log" "$0" check) || {
    echo "navlab slurm: the check job was not submitted; once the array" \
         "has ended: $navlab status $out" >&2
    exit 1
  }
  check=${check%%;*}
  echo "submitted the check job $check (navlab status, then navlab report," \
       "once the array has ended): $logs/check_$check.log"
}

case "${1:-}" in
  submit) submit ;;
  check)
    # the report, once every trial is complete; a report that fails is
    # reported and leaves the check COMPLETED
    "$navlab" "${plugin_path[@]}" status "$out" || exit
    "$navlab" "${plugin_path[@]}" report "$out" ||
      echo "navlab slurm: the report was not made; once the cause is fixed:" \
           "$navlab report $out" >&2 ;;
  "")
    if [ -n "${SLURM_ARRAY_TASK_ID:-}" ]; then run_task; else submit; fi ;;
  *)
    echo "usage: bash $0 [submit] (sbatch runs it as the array's tasks)" >&2
    exit 2 ;;
esac
)BODY";

// A word for bash: single-quoted unless it is plainly safe.
std::string ShellWord(const std::string& s) {
  const bool plain = !s.empty() && std::all_of(s.begin(), s.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) ||
           (c != '\0' && std::strchr("_./=:+,@-", c) != nullptr);
  });
  if (plain) return s;
  std::string quoted = "'";
  for (char c : s)
    quoted += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return quoted + "'";
}

// A bash array assignment of `option value` pairs.
std::string ShellOptionArray(const std::string& name, const std::string& option,
                             const std::vector<std::string>& values) {
  std::string line = name + "=(";
  for (size_t i = 0; i < values.size(); ++i) {
    line +=
        fmt::format("{}{} {}", i == 0 ? "" : " ", option, ShellWord(values[i]));
  }
  return line + ")\n";
}

// A value for an #SBATCH line: sbatch splits them at whitespace, groups
// quoted text and drops a backslash before any character. A backslash that
// survives would also switch off the %A/%a patterns of file names.
std::string SbatchWord(const std::string& s, const std::string& what) {
  if (s.find_first_of("\n\r\\") != std::string::npos) {
    throw UsageError(fmt::format(
        "{} \"{}\" holds a newline or a backslash, which an #SBATCH line "
        "cannot carry\n  hint: choose a path without them (--out DIR)",
        what, s));
  }
  if (s.find_first_of(" \t\"'#") == std::string::npos) return s;
  std::string quoted = "\"";
  for (char c : s) {
    if (c == '"') quoted += '\\';
    quoted += c;
  }
  return quoted + "\"";
}

// A literal path inside a SLURM file name pattern (%A, %a, %j, ...).
std::string PatternLiteral(const std::string& s) {
  std::string out;
  for (char c : s) out += c == '%' ? std::string("%%") : std::string(1, c);
  return out;
}

// The digits of `text` as a number, or nullopt.
std::optional<int64_t> Digits(const std::string& text) {
  int64_t v = 0;
  const char* end = text.data() + text.size();
  auto [ptr, ec] = std::from_chars(text.data(), end, v);
  if (text.empty() || ec != std::errc() || ptr != end || v < 0)
    return std::nullopt;
  return v;
}

// sbatch's time formats: minutes, minutes:seconds, hours:minutes:seconds,
// days-hours, days-hours:minutes, days-hours:minutes:seconds. Seconds, or
// nullopt for anything else.
std::optional<int64_t> SlurmTimeSeconds(const std::string& text) {
  std::string rest = text;
  std::optional<int64_t> days;
  if (const size_t dash = text.find('-'); dash != std::string::npos) {
    days = Digits(text.substr(0, dash));
    if (!days) return std::nullopt;
    rest = text.substr(dash + 1);
  }
  std::vector<int64_t> parts;
  size_t start = 0;
  while (true) {
    const size_t colon = rest.find(':', start);
    const auto v = Digits(rest.substr(start, colon - start));
    if (!v || *v > 1'000'000'000) return std::nullopt;
    parts.push_back(*v);
    if (colon == std::string::npos) break;
    start = colon + 1;
  }
  if (parts.size() > 3) return std::nullopt;
  if (days) {  // d-h, d-h:m, d-h:m:s
    int64_t s = *days * 86400 + parts[0] * 3600;
    if (parts.size() > 1) s += parts[1] * 60;
    if (parts.size() > 2) s += parts[2];
    return s;
  }
  if (parts.size() == 1) return parts[0] * 60;             // m
  if (parts.size() == 2) return parts[0] * 60 + parts[1];  // m:s
  return parts[0] * 3600 + parts[1] * 60 + parts[2];       // h:m:s
}

bool IsSlurmName(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) ||
           (c != '\0' && std::strchr("_.,+-", c) != nullptr);
  });
}

// An absolute, normal path without a trailing separator.
fs::path AbsolutePath(const fs::path& p) {
  fs::path a = fs::absolute(p).lexically_normal();
  if (a.filename().empty() && a.has_parent_path() && a != a.root_path()) {
    a = a.parent_path();
  }
  return a;
}

fs::path DefaultScriptPath(const fs::path& output) {
  return output.parent_path() / (output.filename().string() + ".slurm.sh");
}

// Whether the file's head (where navlab writes it) holds the marker line.
bool HoldsMarker(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::string head(4096, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(in.gcount()));
  return head.find("\n" + std::string(kSlurmScriptMarker) + "\n") !=
         std::string::npos;
}

// The run folder, before anything is written: it must be new, empty, or
// navlab's. A folder that holds another experiment's run is refused here
// rather than by every task after its wait in the queue.
void CheckRunFolder(const fs::path& out, const Experiment& experiment) {
  namespace rf = run_folder;
  std::error_code ec;
  if (fs::exists(out, ec) && !fs::is_directory(out, ec)) {
    throw UsageError(fmt::format(
        "output path {} exists and is not a folder; nothing was written\n"
        "  hint: --out DIR names a folder for the results",
        out.string()));
  }
  if (fs::exists(out, ec) && !fs::is_empty(out, ec) &&
      !fs::is_directory(out / rf::kMetaDir, ec)) {
    throw UsageError(fmt::format(
        "output folder {} exists, is not empty and is not a navlab run "
        "folder; nothing was written\n"
        "  hint: choose another folder with --out DIR",
        out.string()));
  }
  const std::optional<rf::Marker> marker = rf::ReadMarker(out);
  if (marker &&
      marker->identity != rf::ExperimentIdentity(experiment.merged_toml)) {
    throw UsageError(fmt::format(
        "output folder {} holds a run of another experiment (another file or "
        "other --set options); nothing was written\n"
        "  hint: choose another folder with --out DIR",
        out.string()));
  }
}

// Marks a new run folder as this experiment's, as its first task would, so
// that `navlab status` lists the trials before any task has started; makes
// the log folder, which sbatch needs before a task runs.
void PrepareRunFolder(const fs::path& out, const Experiment& experiment) {
  namespace rf = run_folder;
  const fs::path logs = out / rf::kMetaDir / "slurm";
  std::error_code ec;
  fs::create_directories(logs, ec);
  if (ec) {
    throw Error(fmt::format("cannot create the log folder {}: {}",
                            logs.string(), ec.message()));
  }
  // shared, as the tasks take it: a running array does not stop this
  const rf::FileLock lock = rf::LockRunFolder(out, /*shared=*/true);
  if (rf::ReadMarker(out)) return;
  rf::Marker marker;
  marker.identity = rf::ExperimentIdentity(experiment.merged_toml);
  marker.navlab_version = NAVLAB_VERSION;
  for (const auto& t : experiment.trials) marker.trials.push_back(t.id);
  rf::WriteMarker(out, marker);
}

}  // namespace

void CheckSlurmOptions(const SlurmOptions& o) {
  if (!o.time.empty()) {
    const auto seconds = SlurmTimeSeconds(o.time);
    if (!seconds) {
      throw UsageError(fmt::format(
          "--time \"{}\" is not a SLURM time\n  hint: minutes (90), "
          "hours:minutes:seconds (12:00:00) or days-hours:minutes:seconds "
          "(2-00:00:00)",
          o.time));
    }
    if (*seconds < kMinTimeSeconds) {
      throw UsageError(fmt::format(
          "--time {} is too short: SLURM warns a task {} s before its time "
          "limit, so that navlab can save its state\n  hint: --time 5 "
          "(minutes) "
          "or more",
          o.time, kSignalLeadSeconds));
    }
  }
  if (!o.mem.empty()) {
    std::string digits = o.mem;
    if (std::strchr("KMGT", digits.back())) digits.pop_back();
    if (!Digits(digits) || *Digits(digits) == 0) {
      throw UsageError(fmt::format(
          "--mem \"{}\" is not an amount of memory\n  hint: megabytes (4000) "
          "or with a unit K, M, G or T (16G)",
          o.mem));
    }
  }
  for (const auto& [option, value] : {std::pair{"--partition", o.partition},
                                      std::pair{"--account", o.account}}) {
    if (!value.empty() && !IsSlurmName(value)) {
      throw UsageError(fmt::format(
          "{} \"{}\" is not a SLURM name (letters, digits, _ . , + -)\n"
          "  hint: sinfo lists the partitions, sacctmgr show associations "
          "the accounts",
          option, value));
    }
  }
  if (o.cpus < 1 || o.cpus > 4096) {
    throw UsageError(
        fmt::format("--cpus must be in [1, 4096], got {}", o.cpus));
  }
  if (o.array_max < 0) {
    throw UsageError(
        fmt::format("--array-max must be at least 1, got {}", o.array_max));
  }
  if (o.shards < 0) {
    throw UsageError(
        fmt::format("--shards must be at least 1, got {}", o.shards));
  }
}

std::string SlurmScript(const SlurmJob& job) {
  const SlurmOptions& o = job.options;
  const fs::path logs = job.output / ".navlab" / "slurm";
  const int shards = o.shards;
  std::string s = "#!/bin/bash\n";
  s += kSlurmScriptMarker;
  s += "\n#\n";
  s += fmt::format(
      "# Experiment \"{}\" ({}): {} trial(s) as a SLURM job array of {} "
      "task(s)\n"
      "# into {}. Task K runs shard K/{} of the trial list (trial i, in "
      "trials.csv\n"
      "# order, is in shard i % {} + 1) with `navlab run --shard K/{} "
      "--resume`.\n",
      job.name, job.file.string(), job.trials, shards, job.output.string(),
      shards, shards, shards);
  s += fmt::format(
      "#   bash {0}\n"
      "#       submits the array, and a check job that runs `navlab status` "
      "and `navlab report`\n"
      "#       when every task has ended (navlab slurm --submit runs this)\n"
      "#   sbatch {0}\n"
      "#       submits the array only\n"
      "#   sbatch --array=3,7 {0}\n"
      "#       runs tasks 3 and 7 again (their finished trials are skipped)\n",
      ShellWord(o.script.string()));
  s += fmt::format(
      "# {} s before a task's time limit SLURM sends its shell USR1, which "
      "navlab gets as\n"
      "# TERM: navlab saves its state and exits 75, and the task requeues "
      "itself to resume.\n"
      "# On scancel, preemption or scontrol requeue every process gets TERM: "
      "navlab saves,\n"
      "# and a task that SLURM requeues resumes.\n"
      "# Logs: {}/<array job>_<task>.log. See docs/cluster.md.\n",
      kSignalLeadSeconds, logs.string());
  s += fmt::format("#SBATCH --job-name=navlab-{}\n", job.name);
  s += fmt::format("#SBATCH --array=1-{}{}\n", shards,
                   o.array_max > 0 ? fmt::format("%{}", o.array_max) : "");
  s += "#SBATCH --ntasks=1\n";
  s += fmt::format("#SBATCH --cpus-per-task={}\n", o.cpus);
  if (!o.time.empty()) s += fmt::format("#SBATCH --time={}\n", o.time);
  if (!o.mem.empty()) s += fmt::format("#SBATCH --mem={}\n", o.mem);
  if (!o.partition.empty())
    s += fmt::format("#SBATCH --partition={}\n", o.partition);
  if (!o.account.empty()) s += fmt::format("#SBATCH --account={}\n", o.account);
  s += "#SBATCH --requeue\n";
  s += fmt::format("#SBATCH --signal=B:USR1@{}\n", kSignalLeadSeconds);
  s += "#SBATCH --open-mode=append\n";
  s += fmt::format("#SBATCH --output={}\n",
                   SbatchWord(PatternLiteral(logs.string()) + "/%A_%a.log",
                              "the output folder"));
  s += "\n# What the tasks run, from the `navlab slurm` command line.\n";
  s += fmt::format("navlab={}\n", ShellWord(o.navlab.string()));
  std::vector<std::string> plugin_dirs;
  for (const fs::path& d : o.plugin_dirs) plugin_dirs.push_back(d.string());
  s += ShellOptionArray("plugin_path", "--plugin-path", plugin_dirs);
  s += fmt::format("file={}\n", ShellWord(job.file.string()));
  s += fmt::format("out={}\n", ShellWord(job.output.string()));
  s += ShellOptionArray("sets", "--set", o.sets);
  s += fmt::format("name={}\n", ShellWord(job.name));
  s += fmt::format("trials={}\n", job.trials);
  s += fmt::format("shards={}\n", shards);
  s += fmt::format("script={}\n", ShellWord(o.script.string()));
  s += "logs=\"$out/.navlab/slurm\"\n";
  s += kScriptBody;
  return s;
}

void WriteSlurmScript(const fs::path& path, const std::string& text) {
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (fs::exists(status)) {
    if (!fs::is_regular_file(status)) {
      throw UsageError(fmt::format(
          "{} exists and is not a file; nothing was written\n  hint: --script "
          "PATH names the script",
          path.string()));
    }
    if (!HoldsMarker(path)) {
      throw UsageError(fmt::format(
          "{} exists and was not written by `navlab slurm`; it is left alone\n"
          "  hint: --script PATH writes the script elsewhere (or remove the "
          "file)",
          path.string()));
    }
  }
  if (path.has_parent_path()) fs::create_directories(path.parent_path());
  WriteFileAtomic(path, text);
  fs::permissions(
      path,
      fs::perms::owner_exec | fs::perms::group_exec | fs::perms::others_exec,
      fs::perm_options::add, ec);
}

std::string SubmitSlurmScript(const fs::path& script) {
  int pipe_fds[2];
  if (pipe(pipe_fds) != 0) {
    throw Error(fmt::format("cannot submit {}: {}", script.string(),
                            std::strerror(errno)));
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_addclose(&actions, pipe_fds[0]);
  posix_spawn_file_actions_addclose(&actions, pipe_fds[1]);
  std::string bash = "/bin/bash", path = script.string(), mode = "submit";
  char* argv[] = {bash.data(), path.data(), mode.data(), nullptr};
  pid_t pid = 0;
  const int spawned =
      posix_spawn(&pid, bash.c_str(), &actions, nullptr, argv, environ);
  posix_spawn_file_actions_destroy(&actions);
  close(pipe_fds[1]);
  if (spawned != 0) {
    close(pipe_fds[0]);
    throw Error(fmt::format("cannot run {}: {}", bash, std::strerror(spawned)));
  }
  std::string output;
  char buffer[4096];
  ssize_t n = 0;
  while ((n = read(pipe_fds[0], buffer, sizeof buffer)) != 0) {
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) break;
    output.append(buffer, static_cast<size_t>(n));
  }
  close(pipe_fds[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    throw Error(fmt::format(
        "{}submitting {} failed (bash {} submit: {}); the script is written, "
        "submit it with: bash {}",
        output, script.string(), script.string(),
        WIFEXITED(status) ? fmt::format("exit code {}", WEXITSTATUS(status))
                          : "killed by a signal",
        script.string()));
  }
  return output;
}

int RunSlurmCommand(Registry& registry, SlurmOptions o,
                    std::ostream& out) {
  CheckSlurmOptions(o);
  // Every trial is checked as `navlab validate` checks it, so that no task
  // fails on a bad value after waiting in the queue.
  const Experiment experiment = LoadExperiment(o.file, o.sets);
  registry.LoadFor(experiment);
  ResolveTrials(registry, experiment);
  SlurmJob job;
  job.name = experiment.settings.name;
  job.trials = experiment.trials.size();
  job.file = AbsolutePath(o.file);
  // the output folder `navlab run` would use
  o.output = OutputFolder(experiment, o.output.string());
  job.output = AbsolutePath(o.output);
  if (o.shards == 0) o.shards = static_cast<int>(job.trials);
  if (static_cast<size_t>(o.shards) > job.trials) {
    throw UsageError(fmt::format(
        "--shards {} is more than the experiment's {} trial(s): some tasks "
        "would have nothing to run\n  hint: --shards {} (one task per trial, "
        "the default) or fewer",
        o.shards, job.trials, job.trials));
  }
  o.script =
      o.script.empty() ? DefaultScriptPath(job.output) : AbsolutePath(o.script);
  for (fs::path& d : o.plugin_dirs) d = AbsolutePath(d);
  job.options = o;

  CheckRunFolder(job.output, experiment);
  const std::string text = SlurmScript(job);
  WriteSlurmScript(o.script, text);
  PrepareRunFolder(job.output, experiment);
  out << fmt::format(
      "wrote {}: {} trial(s) of \"{}\" as {} array task(s), into {}\n",
      o.script.string(), job.trials, job.name, o.shards, job.output.string());
  if (o.shards > 1000) {
    out << "note: SLURM's default MaxArraySize takes at most 1000 tasks; if "
           "sbatch refuses the array, use --shards 1000 or fewer\n";
  }
  if (!o.submit) {
    out << fmt::format(
        "submit it with: bash {}   (or navlab slurm ... --submit)\n",
        ShellWord(o.script.string()));
    return 0;
  }
  out << SubmitSlurmScript(o.script);
  return 0;
}

}  // namespace navlab
