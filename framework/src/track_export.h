// `navlab export`: writes the tracks of a `navlab run` output folder in the
// layouts that the water-maze analysis tools read, so that their search-
// strategy classifiers and measures can be run on the agents' paths.
//
//   RUN_DIR/{trials.csv, <trial>/{resolved.toml [arena], episodes.csv,
//   trajectories.csv}} --RunExport--> OUT/{navlab_export.toml, ...}
//
// Rtrack (R, >= 2.0): OUT/experiment.csv (the experiment description that
// read_experiment takes), OUT/arenas/arena_<n>.txt (one arena description per
// distinct pool, goal and old goal), OUT/tracks/<track>.tab (format raw.tab).
// Pathfinder (Python): OUT/tracks/arena_<n>/<track>.csv (ezTrack layout), one
// folder per distinct set of arena settings with its settings.txt, and
// OUT/index.csv tying each track file to its trial and episode.
// Both: OUT/missing_tracks.csv lists the episodes that have no track.
// docs/experiments.md ("Export to Rtrack and Pathfinder") is the reference.
#ifndef NAVLAB_SRC_TRACK_EXPORT_H_
#define NAVLAB_SRC_TRACK_EXPORT_H_

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "navlab/export.h"

namespace navlab {

enum class ExportFormat { kRtrack, kPathfinder };

// "rtrack" or "pathfinder"; nullopt for anything else.
NAVLAB_API std::optional<ExportFormat> ParseExportFormat(std::string_view name);
NAVLAB_API std::string_view ExportFormatName(ExportFormat format);

struct ExportOptions {
  std::filesystem::path run_dir;  // a `navlab run` output folder
  ExportFormat format = ExportFormat::kRtrack;
  // The output folder; empty: run_dir / "export_<format>".
  std::filesystem::path output;
  // Replace an existing output folder, only if it holds navlab_export.toml.
  bool overwrite = false;
  // Episodes per day, in [1, 1000000]: episode k of a trial (counted from 0
  // over all its phases) is day k / N + 1, trial k % N + 1.
  int trials_per_day = 4;
  // Duration of one environment step, in seconds, finite and > 0: a pose's
  // time is step * seconds_per_step.
  double seconds_per_step = 1.0;
};

// One episode without a track (a row of missing_tracks.csv).
struct MissingTrack {
  std::string trial;
  std::optional<int64_t> episode;  // none: the whole trial
  std::string reason;
  // True when the run was not asked to record it (trajectory_every).
  bool expected = false;
};

struct ExportSummary {
  std::filesystem::path output;
  int64_t trials = 0;    // trials listed in trials.csv
  int64_t episodes = 0;  // episodes listed in the trials' episodes.csv
  int64_t tracks = 0;    // track files written
  int64_t arenas = 0;  // arena files (Rtrack) or settings folders (Pathfinder)
  // Episodes (or whole trials) without a track, and why, in trials.csv
  // order.
  std::vector<MissingTrack> missing;
};

// Reads options.run_dir and writes the export. Everything that can be
// refused (no run folder, an old run without resolved.toml's [arena], a
// square arena, a bad value) is checked before a file is written: UsageError
// or ConfigError, exit code 2. Trials or episodes without a track are
// reported in the summary and in missing_tracks.csv; the rest is exported.
NAVLAB_API ExportSummary RunExport(const ExportOptions& options);

// What `navlab export` prints: the counts, then one line per run of
// consecutive episodes of a trial that lack a track for the same reason
// (episodes that were not recorded are only counted).
NAVLAB_API std::string ExportReport(const ExportSummary& summary);

}  // namespace navlab

#endif  // NAVLAB_SRC_TRACK_EXPORT_H_
