#include "run_folder.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <regex>
#include <toml++/toml.h>

#include "navlab/error.h"
#include "navlab/io.h"
#include "navlab/params.h"
#include "navlab/random.h"

namespace navlab::run_folder {

namespace fs = std::filesystem;

namespace {

// A TOML string.
std::string Quoted(const std::string& s) { return FormatValue(ParamValue(s)); }

std::string QuotedList(const std::vector<std::string>& items) {
  if (items.empty()) return "[]";
  std::string out = "[\n";
  for (const auto& s : items) out += "  " + Quoted(s) + ",\n";
  return out + "]";
}

toml::table ParseFile(const fs::path& path, const char* what) {
  try {
    return toml::parse_file(path.string());
  } catch (const toml::parse_error& e) {
    throw Error(fmt::format("{} {} cannot be read: {} (line {})\n  hint: navlab "
                            "writes this file; was it edited by hand?",
                            what, path.string(), e.description(),
                            e.source().begin.line));
  }
}

std::vector<std::string> StringList(const toml::table& t, const char* key) {
  std::vector<std::string> out;
  if (const auto* a = t[key].as_array()) {
    for (const auto& v : *a) {
      if (const auto* s = v.as_string()) out.push_back(s->get());
    }
  }
  return out;
}

// Navlab's temporary files: ".<name>.<pid>.<n>.tmp" (io.h), ".<name>.tmp"
// (state files, checkpoints) and the trial's partial trajectories and lock.
bool IsNavlabTemp(const std::string& name) {
  if (name == kPartialTrajectories || name == ".lock" || name == ".model.tmp" ||
      name == std::string(".") + kStateFile + ".tmp") {
    return true;
  }
  static const std::regex pattern(R"(\..+\.[0-9]+\.[0-9]+\.tmp|\.episode_[0-9]{6}\.tmp)");
  return std::regex_match(name, pattern);
}

std::string Relative(const fs::path& p, const fs::path& base) {
  return p.lexically_relative(base).generic_string();
}

// What may be deleted from a folder, found before anything is deleted.
struct Plan {
  std::vector<fs::path> files;    // removed one by one
  std::vector<fs::path> trees;    // navlab's temporary folders, removed whole
  std::vector<fs::path> folders;  // removed if empty afterwards, deepest first
  std::vector<std::string> foreign;
};

void PlanMade(const fs::path& dir, const std::string& marker,
              const fs::path& report_base, Plan& plan);

// Plans the removal of trial folder `dir`'s navlab files.
// `legacy`: a folder of a navlab from before status.toml, whose trials wrote
// these names only.
void PlanTrial(const fs::path& dir, const fs::path& report_base, Plan& plan,
               bool legacy = false) {
  std::set<std::string> known = {kStatusFile, kStateFile, kPartialEpisodes,
                                 "resolved.toml"};
  if (legacy) known.insert({"episodes.csv", "trajectories.csv", "model.safetensors"});
  static const std::regex legacy_checkpoint(
      R"(checkpoints/episode_[0-9]{6}/model\.safetensors)");
  if (fs::exists(dir / kStatusFile)) {
    for (auto& f : ReadTrialStatus(dir).files) known.insert(f);
  }
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    const fs::path& p = it->path();
    const std::string rel = Relative(p, dir);
    const std::string name = p.filename().string();
    if (it->is_symlink()) {
      if (known.count(rel) > 0) {
        plan.files.push_back(p);
      } else {
        plan.foreign.push_back(Relative(p, report_base));
      }
    } else if (it->is_directory()) {
      if (fs::is_regular_file(p / kEvalMarker)) {
        // a `navlab eval` folder (by default <trial>/eval): its own files
        PlanMade(p, kEvalMarker, report_base, plan);
        it.disable_recursion_pending();
      } else if (IsNavlabTemp(name)) {
        plan.trees.push_back(p);
        it.disable_recursion_pending();
      } else {
        plan.folders.push_back(p);
      }
    } else if (known.count(rel) > 0 || IsNavlabTemp(name) ||
               (legacy && std::regex_match(rel, legacy_checkpoint))) {
      plan.files.push_back(p);
    } else {
      plan.foreign.push_back(Relative(p, report_base));
    }
  }
  if (ec) {
    throw Error(fmt::format("cannot list {}: {}", dir.string(), ec.message()));
  }
  plan.folders.push_back(dir);
}

// What made a folder with `marker` (for messages).
const char* MakerOf(const std::string& marker) {
  if (marker == kEvalMarker) return "navlab eval";
  if (marker == kExportMarker) return "navlab export";
  return "navlab report";
}

// Plans the removal of folder `dir` made by eval, export or report (its
// `marker`): the files its maker wrote.
void PlanMade(const fs::path& dir, const std::string& marker,
              const fs::path& report_base, Plan& plan) {
  std::set<std::string> known = {marker};
  // an export of a navlab from before its marker listed the files: the
  // names such an export wrote
  bool legacy_export = false;
  static const std::regex legacy_export_file(
      R"((experiment|index|missing_tracks)\.csv|arenas/[^/]+\.txt|tracks/[^/]+\.tab|tracks/[^/]+/([^/]+\.csv|settings\.txt))");
  if (marker == kEvalMarker) {
    known.insert({"episodes.csv", "trace.csv", "attention.csv", "hidden.csv"});
  } else if (fs::is_regular_file(dir / marker)) {
    const toml::table t = ParseFile(dir / marker, MakerOf(marker));
    legacy_export = marker == kExportMarker && !t.contains("files");
    for (auto& f : StringList(t, "files")) known.insert(f);
  }
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    const fs::path& p = it->path();
    if (it->is_directory() && !it->is_symlink()) {
      plan.folders.push_back(p);
    } else if (known.count(Relative(p, dir)) > 0 ||
               IsNavlabTemp(p.filename().string()) ||
               (legacy_export &&
                std::regex_match(Relative(p, dir), legacy_export_file))) {
      plan.files.push_back(p);
    } else {
      plan.foreign.push_back(Relative(p, report_base));
    }
  }
  if (ec) {
    throw Error(fmt::format("cannot list {}: {}", dir.string(), ec.message()));
  }
  plan.folders.push_back(dir);
}

[[noreturn]] void RefuseForeign(const fs::path& out, const Plan& plan,
                                const char* what) {
  const size_t shown = std::min<size_t>(plan.foreign.size(), 5);
  std::vector<std::string> names(plan.foreign.begin(),
                                 plan.foreign.begin() + static_cast<long>(shown));
  throw UsageError(fmt::format(
      "{} refuses to delete {}: it holds {} file(s) navlab did not write "
      "({}{}); nothing was deleted\n  hint: move them away, or choose "
      "another folder with --out DIR",
      what, out.string(), plan.foreign.size(), fmt::join(names, ", "),
      plan.foreign.size() > shown ? ", ..." : ""));
}

void Execute(const Plan& plan) {
  std::error_code ec;
  for (const auto& f : plan.files) {
    fs::remove(f, ec);
    if (ec) throw Error(fmt::format("cannot remove {}: {}", f.string(), ec.message()));
  }
  for (const auto& t : plan.trees) {
    fs::remove_all(t, ec);
    if (ec) throw Error(fmt::format("cannot remove {}: {}", t.string(), ec.message()));
  }
  std::vector<fs::path> folders = plan.folders;
  // deepest first
  std::sort(folders.begin(), folders.end(), [](const fs::path& a, const fs::path& b) {
    return std::distance(a.begin(), a.end()) > std::distance(b.begin(), b.end());
  });
  for (const auto& d : folders) {
    if (fs::is_directory(d, ec) && fs::is_empty(d, ec)) fs::remove(d, ec);
  }
}

}  // namespace

bool IsWithin(const fs::path& inner, const fs::path& outer) {
  std::error_code ec;
  const fs::path o = fs::weakly_canonical(outer, ec);
  if (ec) return true;
  const fs::path i = fs::weakly_canonical(inner, ec);
  if (ec) return true;
  return std::mismatch(o.begin(), o.end(), i.begin(), i.end()).first == o.end();
}

std::string ExperimentIdentity(const std::string& merged_toml) {
  return fmt::format("{:016x}", HashName(merged_toml));
}

std::optional<Marker> ReadMarker(const fs::path& out) {
  const fs::path path = out / kMetaDir / kMarkerFile;
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return std::nullopt;
  const toml::table t = ParseFile(path, "run marker");
  Marker m;
  m.identity = t["experiment_identity"].value_or(std::string());
  m.navlab_version = t["navlab_version"].value_or(std::string());
  m.trials = StringList(t, "trials");
  return m;
}

void WriteMarker(const fs::path& out, const Marker& marker) {
  fs::create_directories(out / kMetaDir);
  WriteFileAtomic(
      out / kMetaDir / kMarkerFile,
      fmt::format("# Marks this folder as the output of a navlab run; navlab run "
                  "--overwrite deletes\n# only what such a folder's trials "
                  "wrote, and --resume continues only the\n# experiment named "
                  "here.\nexperiment_identity = {}\nnavlab_version = {}\n"
                  "trials = {}\n",
                  Quoted(marker.identity), Quoted(marker.navlab_version),
                  QuotedList(marker.trials)));
}

// --- locks --------------------------------------------------------------------------

std::optional<FileLock> FileLock::TryAcquire(const fs::path& path, bool shared) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    throw Error(fmt::format("cannot open lock file {}: {}", path.string(),
                            std::strerror(errno)));
  }
  if (::flock(fd, (shared ? LOCK_SH : LOCK_EX) | LOCK_NB) != 0) {
    const int saved = errno;
    ::close(fd);
    if (saved == EWOULDBLOCK) return std::nullopt;
    throw Error(fmt::format("cannot lock {}: {}", path.string(), std::strerror(saved)));
  }
  return FileLock(fd);
}

FileLock& FileLock::operator=(FileLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = other.fd_;
    other.fd_ = -1;
  }
  return *this;
}

FileLock::~FileLock() {
  if (fd_ >= 0) ::close(fd_);  // closing drops the flock
}

FileLock LockRunFolder(const fs::path& out, bool shared) {
  std::error_code ec;
  fs::create_directories(out / kMetaDir, ec);
  if (ec) {
    throw UsageError(fmt::format(
        "cannot create {}: {}; nothing was run\n  hint: --out DIR names a "
        "folder you can write to",
        (out / kMetaDir).string(), ec.message()));
  }
  auto lock = FileLock::TryAcquire(out / kMetaDir / "lock", shared);
  if (!lock) {
    throw UsageError(fmt::format(
        "output folder {} is in use by another navlab run; nothing was run\n"
        "  hint: wait for it to finish (navlab status {}), or choose another "
        "folder with --out DIR",
        out.string(), out.string()));
  }
  return std::move(*lock);
}

bool RunFolderInUse(const fs::path& out) {
  const fs::path path = out / kMetaDir / "lock";
  std::error_code ec;
  if (!fs::exists(path, ec)) return false;
  // A shared probe succeeds beside shards (shared holders), so probe
  // exclusively: it fails while anyone holds the lock.
  return !FileLock::TryAcquire(path, false).has_value();
}

const char* ReservedName(const std::string& name) {
  if (name == "experiment.toml" || name == "trials.csv") {
    return "navlab run writes experiment.toml and trials.csv beside the "
           "trial folders";
  }
  if (name == "report") return "navlab report writes into report/";
  if (name.rfind("export_", 0) == 0) {
    return "navlab export writes into export_<format>/";
  }
  if (!name.empty() && name[0] == '.') {
    return "names starting with '.' are navlab's own (.navlab/, temporary "
           "files)";
  }
  return nullptr;
}

std::vector<std::string> ListFiles(const fs::path& dir) {
  std::vector<std::string> files;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (it->is_directory() && !it->is_symlink()) continue;
    files.push_back(Relative(it->path(), dir));
  }
  if (ec) {
    throw Error(fmt::format("cannot list {}: {}", dir.string(), ec.message()));
  }
  std::sort(files.begin(), files.end());
  return files;
}

// --- trial status ---------------------------------------------------------------------

const char* StateName(TrialStatus::State state) {
  switch (state) {
    case TrialStatus::State::kNotStarted: return "not started";
    case TrialStatus::State::kPartial: return "partial";
    case TrialStatus::State::kComplete: return "complete";
    case TrialStatus::State::kFailed: return "failed";
  }
  return "?";
}

TrialStatus ReadTrialStatus(const fs::path& dir) {
  TrialStatus s;
  const fs::path path = dir / kStatusFile;
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return s;
  const toml::table t = ParseFile(path, "trial status");
  const std::string state = t["state"].value_or(std::string());
  if (state == "complete") {
    s.state = TrialStatus::State::kComplete;
  } else if (state == "partial") {
    s.state = TrialStatus::State::kPartial;
  } else if (state == "failed") {
    s.state = TrialStatus::State::kFailed;
  } else {
    throw Error(fmt::format("trial status {} has state = \"{}\"; expected "
                            "complete, partial or failed",
                            path.string(), state));
  }
  s.episodes_done = t["episodes_done"].value_or(int64_t{0});
  s.episodes = t["episodes"].value_or(int64_t{0});
  s.seconds = t["seconds"].value_or(0.0);
  s.error = t["error"].value_or(std::string());
  s.files = StringList(t, "files");
  return s;
}

void WriteTrialStatus(const fs::path& dir, const TrialStatus& status) {
  std::vector<std::string> files = status.files;
  std::sort(files.begin(), files.end());
  files.erase(std::unique(files.begin(), files.end()), files.end());
  std::string text = fmt::format(
      "# The state of this trial, written by navlab run.\nstate = {}\n"
      "episodes_done = {}\nepisodes = {}\n",
      Quoted(status.state == TrialStatus::State::kNotStarted
                 ? "partial"
                 : StateName(status.state)),
      status.episodes_done, status.episodes);
  if (status.state == TrialStatus::State::kPartial) {
    text += fmt::format("seconds = {:.1f}\n", status.seconds);
  }
  if (!status.error.empty()) text += "error = " + Quoted(status.error) + "\n";
  text += "files = " + QuotedList(files) + "\n";
  WriteFileAtomic(dir / kStatusFile, text);
}

// --- removal ---------------------------------------------------------------------------

void RemoveRunOutputs(const fs::path& out, const std::vector<fs::path>& keep) {
  std::error_code ec;
  if (IsWithin(fs::current_path(ec), out)) {
    throw UsageError(fmt::format(
        "--overwrite refuses to delete {}: it contains the working folder",
        out.string()));
  }
  for (const fs::path& k : keep) {
    if (IsWithin(k, out)) {
      throw UsageError(fmt::format(
          "--overwrite refuses to delete {}: it contains {}\n  hint: keep "
          "experiment files outside the output folder",
          out.string(), k.string()));
    }
  }
  std::optional<Marker> marker = ReadMarker(out);
  const bool legacy = !marker && fs::is_regular_file(out / "experiment.toml", ec) &&
                      fs::is_regular_file(out / "trials.csv", ec);
  if (legacy) {
    // A run of a navlab from before the marker: its trials.csv names the
    // trials (the first column).
    marker = Marker();
    std::ifstream in(out / "trials.csv");
    std::string line;
    std::getline(in, line);  // header
    while (std::getline(in, line)) {
      std::string id;
      if (!line.empty() && line[0] == '"') {
        for (size_t i = 1; i < line.size(); ++i) {
          if (line[i] == '"' && i + 1 < line.size() && line[i + 1] == '"') {
            id += '"';
            ++i;
          } else if (line[i] == '"') {
            break;
          } else {
            id += line[i];
          }
        }
      } else {
        id = line.substr(0, line.find(','));
      }
      if (!id.empty()) marker->trials.push_back(id);
    }
  }
  if (!marker) {
    throw UsageError(fmt::format(
        "--overwrite refuses to delete {}: it is not a navlab run folder (no "
        "{}/{}); nothing was deleted\n  hint: choose another folder with "
        "--out DIR",
        out.string(), kMetaDir, kMarkerFile));
  }
  Plan plan;
  std::set<fs::path> trial_dirs;
  std::set<fs::path> ancestors;  // folders on the way to a trial folder
  for (const auto& id : marker->trials) {
    const fs::path rel = fs::path(id).lexically_normal();
    if (rel.empty() || rel.is_absolute() || *rel.begin() == "..") continue;
    trial_dirs.insert(out / rel);
    for (fs::path p = rel.parent_path(); !p.empty(); p = p.parent_path()) {
      ancestors.insert(out / p);
    }
  }
  // Walk the top, the ancestors' levels, and the trial folders.
  std::vector<fs::path> pending = {out};
  while (!pending.empty()) {
    const fs::path dir = pending.back();
    pending.pop_back();
    for (auto it = fs::directory_iterator(dir, ec); !ec && it != fs::directory_iterator();
         it.increment(ec)) {
      const fs::path& p = it->path();
      const std::string name = p.filename().string();
      const bool is_dir = it->is_directory() && !it->is_symlink();
      if (dir == out && name == kMetaDir && is_dir) {
        for (auto m = fs::recursive_directory_iterator(p, ec);
             !ec && m != fs::recursive_directory_iterator(); m.increment(ec)) {
          if (m->path() == p / "lock") continue;  // held by this run
          if (m->is_directory() && !m->is_symlink()) {
            plan.folders.push_back(m->path());
          } else {
            plan.files.push_back(m->path());
          }
        }
      } else if (dir == out && !is_dir &&
                 (name == "experiment.toml" || name == "trials.csv" || IsNavlabTemp(name))) {
        plan.files.push_back(p);
      } else if (is_dir && trial_dirs.count(p) > 0) {
        PlanTrial(p, out, plan, legacy);
      } else if (dir == out && is_dir &&
                 fs::is_regular_file(p / kReportMarker, ec)) {
        PlanMade(p, kReportMarker, out, plan);
      } else if (dir == out && is_dir &&
                 fs::is_regular_file(p / kExportMarker, ec)) {
        PlanMade(p, kExportMarker, out, plan);
      } else if (dir == out && is_dir && IsNavlabTemp(name)) {
        plan.trees.push_back(p);  // a report being made when its process died
      } else if (is_dir && ancestors.count(p) > 0) {
        plan.folders.push_back(p);
        pending.push_back(p);
      } else {
        plan.foreign.push_back(Relative(p, out) + (is_dir ? "/" : ""));
      }
    }
    if (ec) throw Error(fmt::format("cannot list {}: {}", dir.string(), ec.message()));
  }
  if (!plan.foreign.empty()) RefuseForeign(out, plan, "--overwrite");
  Execute(plan);
}

// --- report folders --------------------------------------------------------

void WriteReportMarker(const fs::path& dir, const fs::path& run_dir,
                       const std::vector<std::string>& files) {
  std::vector<std::string> sorted = files;
  std::sort(sorted.begin(), sorted.end());
  WriteFileAtomic(
      dir / kReportMarker,
      fmt::format("# Written by navlab report: the report of the run folder "
                  "below, made of these\n# files. navlab report and navlab run "
                  "--overwrite replace or delete only them.\nrun = {}\n"
                  "files = {}\n",
                  Quoted(run_dir.string()), QuotedList(sorted)));
}

namespace {

// What deleting folder `dir` of `marker`'s kind would delete; refuses as
// RemoveMadeFolder.
Plan PlanMadeRemoval(const fs::path& dir, const std::string& marker,
                     const char* what) {
  std::error_code ec;
  if (!fs::is_regular_file(dir / marker, ec)) {
    throw UsageError(fmt::format(
        "{} refuses to replace {}: it was not made by {} (no {}); nothing "
        "was deleted\n  hint: move it away, or choose another folder with "
        "--out DIR",
        what, dir.string(), MakerOf(marker), marker));
  }
  Plan plan;
  PlanMade(dir, marker, dir, plan);
  if (!plan.foreign.empty()) RefuseForeign(dir, plan, what);
  return plan;
}

}  // namespace

void CheckMadeFolderRemovable(const fs::path& dir, const std::string& marker,
                              const char* what) {
  PlanMadeRemoval(dir, marker, what);
}

void RemoveMadeFolder(const fs::path& dir, const std::string& marker,
                      const char* what) {
  Execute(PlanMadeRemoval(dir, marker, what));
}

// --- staged output folders -------------------------------------------------

namespace {

// A new name beside `path`, as navlab's temporary files are named.
fs::path TempSibling(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  const fs::path parent =
      path.parent_path().empty() ? fs::path(".") : path.parent_path();
  return parent / fmt::format(".{}.{}.{}.tmp", path.filename().string(),
                              getpid(), counter.fetch_add(1));
}

}  // namespace

StagedFolder::StagedFolder(fs::path out, StagedFolderPolicy policy)
    : out_(std::move(out)), policy_(std::move(policy)) {
  std::error_code ec;
  if (out_.empty()) throw UsageError("the output folder name is empty");
  out_ = out_.lexically_normal();
  // "DIR/" names DIR: the new folder goes beside it
  if (out_.filename().empty() && out_.has_parent_path()) {
    out_ = out_.parent_path();
  }
  // A link to a folder stands for the folder: the results go where it points.
  if (fs::is_symlink(out_, ec) && fs::is_directory(out_, ec)) {
    out_ = fs::canonical(out_, ec);
  }
  // The new folder goes beside the output folder, so the output folder is
  // never the working folder ("." or its absolute name), nor contains it.
  if (IsWithin(fs::current_path(ec), out_)) {
    throw UsageError(fmt::format(
        "output folder {} is the working folder or contains it; nothing was "
        "written\n  hint: {} names a folder inside the working folder or "
        "beside it",
        out_.string(), policy_.option));
  }
  CheckOut();
  dir_ = TempSibling(out_);
  fs::create_directories(dir_.parent_path(), ec);
  if (!fs::create_directory(dir_, ec) || ec) {
    throw UsageError(fmt::format(
        "cannot create output folder {}: {}; nothing was written\n  hint: {} "
        "names a folder you can write to",
        out_.string(), ec ? ec.message() : "a file of its temporary name exists",
        policy_.option));
  }
}

StagedFolder::~StagedFolder() {
  if (committed_ || dir_.empty()) return;
  std::error_code ec;
  fs::remove_all(dir_, ec);
}

void StagedFolder::CheckOut() const {
  std::error_code ec;
  const char* maker = MakerOf(policy_.marker);
  if (!fs::exists(out_, ec)) return;
  if (!fs::is_directory(out_, ec)) {
    throw UsageError(fmt::format(
        "output path {} exists and is not a folder; nothing was written\n"
        "  hint: {} names a folder for the results",
        out_.string(), policy_.option));
  }
  if (fs::is_empty(out_, ec)) return;
  if (!policy_.overwrite) {
    throw UsageError(fmt::format(
        "output folder {} exists and is not empty; nothing was written\n"
        "  hint: pass --overwrite to replace it, or {} for another folder",
        out_.string(), policy_.option));
  }
  // (the working folder: refused by the constructor)
  for (const fs::path& keep : policy_.keep) {
    if (IsWithin(keep, out_)) {
      throw UsageError(fmt::format("{} refuses to replace {}: it contains {}\n"
                                   "  hint: choose another folder with {}",
                                   maker, out_.string(), keep.string(),
                                   policy_.option));
    }
  }
  CheckMadeFolderRemovable(out_, policy_.marker, maker);
}

void StagedFolder::Commit() {
  CheckOut();  // what is there may have changed while the results were made
  std::error_code ec;
  // The old folder is moved aside, the new one put in its place, and only
  // then the old one deleted: a failed rename loses neither.
  fs::path old;
  if (fs::exists(out_, ec)) {
    if (fs::is_empty(out_, ec)) {
      fs::remove(out_, ec);
    } else {
      old = TempSibling(out_);
      fs::rename(out_, old, ec);
      if (ec) {
        throw Error(fmt::format("cannot move {} aside to replace it: {}",
                                out_.string(), ec.message()));
      }
    }
  }
  fs::rename(dir_, out_, ec);
  if (ec) {
    std::error_code back;
    if (!old.empty()) fs::rename(old, out_, back);
    throw Error(fmt::format("cannot rename {} to {}: {}", dir_.string(),
                            out_.string(), ec.message()));
  }
  committed_ = true;
  if (!old.empty()) {
    try {
      RemoveMadeFolder(old, policy_.marker, MakerOf(policy_.marker));
    } catch (const Error&) {
      // left under its temporary name, which --overwrite and a resumed run
      // delete; the results are in place
    }
  }
}

void RemoveTempFiles(const fs::path& dir) {
  std::error_code ec;
  for (const fs::path& d : {dir, dir / "checkpoints"}) {
    if (!fs::is_directory(d, ec)) continue;
    std::vector<fs::path> temps;
    for (auto it = fs::directory_iterator(d, ec); !ec && it != fs::directory_iterator();
         it.increment(ec)) {
      const std::string name = it->path().filename().string();
      if (name != ".lock" && name != kPartialTrajectories && IsNavlabTemp(name)) {
        temps.push_back(it->path());
      }
    }
    for (const auto& t : temps) fs::remove_all(t, ec);
  }
}

void RemoveTrialOutputs(const fs::path& dir) {
  Plan plan;
  PlanTrial(dir, dir, plan);
  // keep the folder itself, and its lock (held by the caller)
  plan.folders.pop_back();
  plan.files.erase(std::remove(plan.files.begin(), plan.files.end(), dir / ".lock"),
                   plan.files.end());
  if (!plan.foreign.empty()) RefuseForeign(dir, plan, "restarting the trial");
  Execute(plan);
}

}  // namespace navlab::run_folder
