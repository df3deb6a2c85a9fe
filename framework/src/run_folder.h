// The output folder of `navlab run`: what marks it as navlab's, who may
// write into it, what state each trial is in, and what --overwrite may
// delete.
//
//   <out>/.navlab/run.toml     the marker: the experiment's identity (a hash
//                              of the merged experiment file), the navlab
//                              version and the trial ids
//   <out>/.navlab/lock         an advisory lock (flock): exclusive for a
//                              whole run, shared for the shards of one
//                              (--shard); the kernel drops it when its
//                              process dies, so a stale lock cannot exist
//   <out>/experiment.toml, trials.csv
//   <out>/<trial>/status.toml  complete / partial at episode k / failed,
//                              and every file the trial wrote
//   <out>/<trial>/.lock        the trial's lock, held by the process running it
//   <out>/<trial>/state.navlab the saved state of an unfinished trial
//                              (navlab/state.h), removed when it completes
//   <out>/report/              what `navlab report` made (report.h), with
//                              navlab_report.toml listing its files
//
// A trial folder without status.toml has not started. A complete trial's
// status.toml and every other file it lists are the same bytes whether or not
// the trial was interrupted and resumed.
#ifndef NAVLAB_SRC_RUN_FOLDER_H_
#define NAVLAB_SRC_RUN_FOLDER_H_

#include <cstdint>
#include <filesystem>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "navlab/export.h"

namespace navlab::run_folder {

inline constexpr const char* kMetaDir = ".navlab";
inline constexpr const char* kMarkerFile = "run.toml";
inline constexpr const char* kStatusFile = "status.toml";
inline constexpr const char* kStateFile = "state.navlab";
inline constexpr const char* kPartialEpisodes = "episodes.partial.csv";
inline constexpr const char* kPartialTrajectories = ".trajectories.csv.partial";
inline constexpr const char* kReportMarker = "navlab_report.toml";
inline constexpr const char* kEvalMarker = "eval.toml";
inline constexpr const char* kExportMarker = "navlab_export.toml";

// Why a variant may not be named `name`, or nullptr: its trials go into a
// folder of its name, beside the experiment files, the report and export
// folders and navlab's hidden files (the marker folder, temporary files).
NAVLAB_API const char* ReservedName(const std::string& name);

// Every file under `dir`, relative, '/'-separated, sorted (a symbolic link
// counts as a file).
NAVLAB_API std::vector<std::string> ListFiles(const std::filesystem::path& dir);

// What marks a folder as a navlab run's output.
struct NAVLAB_API Marker {
  std::string identity;  // ExperimentIdentity of the experiment it was made from
  std::string navlab_version;
  std::vector<std::string> trials;  // ids, in trials.csv order
};

// A hash of the merged experiment file (what --set and extends made of it):
// two runs with the same identity run the same trials.
NAVLAB_API std::string ExperimentIdentity(const std::string& merged_toml);

// The marker of `out`, or nothing if it has none. Throws Error for a marker
// that cannot be read.
NAVLAB_API std::optional<Marker> ReadMarker(const std::filesystem::path& out);
// Writes the marker atomically (creating .navlab/).
NAVLAB_API void WriteMarker(const std::filesystem::path& out, const Marker& marker);

// An advisory lock on a file, released when the object (or its process) dies.
class NAVLAB_API FileLock {
 public:
  // Takes the lock on `path` (created if missing) without waiting; nothing
  // if another process holds it (exclusively, or at all when `shared` is
  // false). Throws Error if the file cannot be opened.
  static std::optional<FileLock> TryAcquire(const std::filesystem::path& path,
                                            bool shared);
  FileLock(FileLock&& other) noexcept : fd_(other.fd_) { other.fd_ = -1; }
  FileLock& operator=(FileLock&& other) noexcept;
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;
  ~FileLock();

 private:
  explicit FileLock(int fd) : fd_(fd) {}
  int fd_ = -1;
};

// Locks run folder `out` for a whole run (shared = false) or one shard of it
// (shared = true). Throws UsageError (exit 2) naming the folder when another
// run holds it.
NAVLAB_API FileLock LockRunFolder(const std::filesystem::path& out, bool shared);

// Whether some process holds `out`'s lock (for navlab status).
NAVLAB_API bool RunFolderInUse(const std::filesystem::path& out);

struct NAVLAB_API TrialStatus {
  enum class State { kNotStarted, kPartial, kComplete, kFailed };
  State state = State::kNotStarted;
  int64_t episodes_done = 0;
  int64_t episodes = 0;
  // Wall-clock seconds the trial has run (partial trials only: a complete
  // trial's status holds nothing that differs between runs).
  double seconds = 0.0;
  std::string error;  // failed trials: the message
  // Every file the trial wrote, relative to its folder, sorted.
  std::vector<std::string> files;
};

NAVLAB_API const char* StateName(TrialStatus::State state);
// The status of the trial folder `dir` (kNotStarted without status.toml).
// Throws Error naming the file for an unreadable one.
NAVLAB_API TrialStatus ReadTrialStatus(const std::filesystem::path& dir);
NAVLAB_API void WriteTrialStatus(const std::filesystem::path& dir,
                                 const TrialStatus& status);

// True if `inner` is `outer` or lies inside it, both resolved. When a path
// cannot be resolved `outer` counts as containing it: refusing is safe.
NAVLAB_API bool IsWithin(const std::filesystem::path& inner,
                         const std::filesystem::path& outer);

// Writes `dir`'s marker: the report of run folder `run_dir`, made of `files`.
NAVLAB_API void WriteReportMarker(const std::filesystem::path& dir,
                                  const std::filesystem::path& run_dir,
                                  const std::vector<std::string>& files);

// The folders that `navlab eval`, `navlab export` and `navlab report` make
// are known by their marker: eval.toml (with episodes.csv, trace.csv,
// attention.csv and hidden.csv beside it), navlab_export.toml and
// navlab_report.toml (which list their files under `files`).
//
// Deletes such a folder `dir` (of `marker`'s kind): the files its maker
// wrote, the marker, and the folders that are empty afterwards. Refuses,
// deleting nothing, with UsageError when `dir` has no such marker or holds
// anything else; `what` names the caller in the message.
NAVLAB_API void RemoveMadeFolder(const std::filesystem::path& dir,
                                 const std::string& marker, const char* what);
// Throws as RemoveMadeFolder would, deleting nothing.
NAVLAB_API void CheckMadeFolderRemovable(const std::filesystem::path& dir,
                                         const std::string& marker,
                                         const char* what);

// What a StagedFolder may replace, and how its messages name things.
struct StagedFolderPolicy {
  std::string marker = kEvalMarker;  // the kind of folder, as above
  // Whether an existing non-empty folder of that kind is replaced (eval and
  // export: --overwrite; report: always).
  bool overwrite = false;
  // Never deleted, nor any folder that contains one of them (besides the
  // working folder, which is always kept).
  std::vector<std::filesystem::path> keep;
  std::string option = "--out DIR";  // for hints
};

// An output folder of eval, export or report, written whole or not at all:
// the results go into a new folder beside `out`, named as navlab's temporary
// files are (".<name>.<pid>.<n>.tmp": --overwrite and a resumed run delete
// it after a crash), and Commit puts it in `out`'s place. A failed command
// leaves `out` as it was.
class NAVLAB_API StagedFolder {
 public:
  // Checks `out` and creates the new folder. Refuses (UsageError, exit code
  // 2, nothing written) a path that is not a folder, and a non-empty folder
  // unless `policy.overwrite` allows it and the folder is of the policy's
  // kind, holds nothing else, and contains neither the working folder nor a
  // path of `policy.keep`.
  StagedFolder(std::filesystem::path out, StagedFolderPolicy policy);
  ~StagedFolder();  // deletes the new folder unless committed
  StagedFolder(const StagedFolder&) = delete;
  StagedFolder& operator=(const StagedFolder&) = delete;

  const std::filesystem::path& dir() const { return dir_; }  // where to write
  const std::filesystem::path& out() const { return out_; }
  // Checks `out` again, deletes what the old folder held (as
  // RemoveMadeFolder) and renames the new folder to `out`.
  void Commit();

 private:
  void CheckOut() const;

  std::filesystem::path out_;
  std::filesystem::path dir_;
  StagedFolderPolicy policy_;
  bool committed_ = false;
};

// Deletes every file navlab wrote into run folder `out` (the marker's trials'
// files as their status lists them, navlab's temporary files, the experiment
// files, .navlab/ except its lock, and report folders as their markers list
// them), and the folders that are empty
// afterwards. Refuses, deleting nothing, with UsageError listing what is not
// navlab's when the folder holds anything else, has no marker, or contains a
// path of `keep` (the experiment file, the working folder).
NAVLAB_API void RemoveRunOutputs(const std::filesystem::path& out,
                                 const std::vector<std::filesystem::path>& keep);

// Deletes navlab's temporary files in `dir` and its checkpoints/ folder:
// the leftovers of a killed process. Only for a folder whose lock the caller
// holds.
NAVLAB_API void RemoveTempFiles(const std::filesystem::path& dir);

// Deletes what a trial wrote into `dir` so it can start again from episode
// 0; refuses (UsageError, nothing deleted) when the folder holds other files.
NAVLAB_API void RemoveTrialOutputs(const std::filesystem::path& dir);

}  // namespace navlab::run_folder

#endif  // NAVLAB_SRC_RUN_FOLDER_H_
