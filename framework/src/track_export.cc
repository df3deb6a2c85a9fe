#include "track_export.h"

#include <fmt/format.h>
#include <toml++/toml.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <system_error>

#include "csv_reader.h"
#include "navlab/error.h"
#include "navlab/io.h"
#include "navlab/params.h"
#include "run_folder.h"
#include "runner.h"

namespace navlab {

namespace fs = std::filesystem;

namespace {

constexpr const char* kOldRunHint =
    "runs of a navlab that did not yet write it lack it; rerun the "
    "experiment with a current navlab: navlab run {}/experiment.toml --out DIR";

// --- reading -----------------------------------------------------------------

struct Circle {
  double x = 0.0, y = 0.0, r = 0.0;
};

// Equal up to the rounding of a decimal round trip, relative to the pool.
bool Same(const Circle& a, const Circle& b, double scale) {
  const double tol = 1e-9 * std::max(1.0, scale);
  return std::abs(a.x - b.x) <= tol && std::abs(a.y - b.y) <= tol &&
         std::abs(a.r - b.r) <= tol;
}

// resolved.toml's [arena] table, written by navlab for analysis.
struct ArenaInfo {
  std::string shape;
  Circle pool;      // centre and radius (half the side of a square)
  Circle platform;  // the acquisition platform
  SourceLocation shape_where;
  std::optional<int64_t> trajectory_every;  // [experiment], when given
};

SourceLocation Loc(const toml::source_region& s, const fs::path& file) {
  return {file.string(), static_cast<int>(s.begin.line),
          static_cast<int>(s.begin.column)};
}

ArenaInfo ReadArena(const fs::path& file, const fs::path& run_dir) {
  toml::table table;
  try {
    table = toml::parse_file(file.string());
  } catch (const toml::parse_error& e) {
    throw ConfigError(Loc(e.source(), file), "", std::string(e.description()));
  }
  const std::string hint = fmt::format(kOldRunHint, run_dir.string());
  const toml::table* arena = table["arena"].as_table();
  if (!arena) {
    throw ConfigError(
        {file.string(), 0, 0}, "arena",
        "no [arena] table, the arena geometry that the export needs", hint);
  }
  const SourceLocation arena_where = Loc(arena->source(), file);
  auto node = [&](const char* key) -> const toml::node& {
    const toml::node* n = arena->get(key);
    if (!n) {
      throw ConfigError(arena_where, std::string("arena.") + key,
                        fmt::format("[arena] has no key `{}`", key), hint);
    }
    return *n;
  };
  auto number = [&](const char* key) {
    const toml::node& n = node(key);
    const std::optional<double> v = n.value<double>();
    if (!v || !std::isfinite(*v)) {
      throw ConfigError(Loc(n.source(), file), std::string("arena.") + key,
                        fmt::format("arena.{} must be a finite number", key));
    }
    return *v;
  };
  auto point = [&](const char* key) {
    const toml::node& n = node(key);
    const toml::array* a = n.as_array();
    std::optional<double> x, y;
    if (a && a->size() == 2) {
      x = (*a)[0].value<double>();
      y = (*a)[1].value<double>();
    }
    if (!x || !y || !std::isfinite(*x) || !std::isfinite(*y)) {
      throw ConfigError(Loc(n.source(), file), std::string("arena.") + key,
                        fmt::format("arena.{} must be [x, y], two finite "
                                    "numbers",
                                    key));
    }
    return std::pair<double, double>(*x, *y);
  };
  ArenaInfo out;
  const toml::node& shape = node("shape");
  out.shape = shape.value<std::string>().value_or("");
  out.shape_where = Loc(shape.source(), file);
  const auto [cx, cy] = point("centre");
  const auto [px, py] = point("platform");
  out.pool = {cx, cy, number("radius")};
  out.platform = {px, py, number("platform_radius")};
  if (out.pool.r <= 0 || out.platform.r <= 0) {
    throw ConfigError(arena_where, "arena.radius",
                      "arena.radius and arena.platform_radius must be > 0");
  }
  if (auto every = table["experiment"]["trajectory_every"].value<int64_t>()) {
    out.trajectory_every = *every;
  }
  return out;
}

// A row of episodes.csv.
struct Episode {
  int64_t episode = 0;
  std::string phase;
  Circle platform;  // its site, also when it is removed (a probe)
  bool present = true;
  int64_t index = 0;  // position in episodes.csv, from 0
};

std::vector<Episode> ReadEpisodes(const fs::path& file,
                                  const fs::path& run_dir) {
  CsvReader reader(file);
  const CsvColumns columns(reader, fmt::format(kOldRunHint, run_dir.string()));
  const size_t episode = columns.Require("episode");
  const size_t phase = columns.Require("phase");
  const size_t px = columns.Require("platform_x");
  const size_t py = columns.Require("platform_y");
  const size_t pr = columns.Require("platform_radius");
  const size_t present = columns.Require("platform_present");
  std::vector<Episode> out;
  std::set<int64_t> seen;
  std::vector<std::string> f;
  while (reader.Next(f)) {
    if (IsBlankRecord(f)) continue;
    columns.Check(reader, f);
    Episode e;
    e.episode = CsvInt(f[episode], reader, "episode");
    e.phase = f[phase];
    e.platform = {CsvDouble(f[px], reader, "platform_x"),
                  CsvDouble(f[py], reader, "platform_y"),
                  CsvDouble(f[pr], reader, "platform_radius")};
    const int64_t p = CsvInt(f[present], reader, "platform_present");
    if (p != 0 && p != 1) {
      throw ConfigError(reader.Where(), "platform_present",
                        fmt::format("`platform_present` is {}, not 0 or 1", p));
    }
    e.present = p == 1;
    e.index = static_cast<int64_t>(out.size());
    if (!seen.insert(e.episode).second) {
      throw ConfigError(reader.Where(), "episode",
                        fmt::format("episode {} is listed twice", e.episode));
    }
    out.push_back(std::move(e));
  }
  return out;
}

// --- what is written ---------------------------------------------------------

// An arena with its goal and, after a reversal, its old goal: one Rtrack
// arena file or one Pathfinder settings folder.
struct ArenaSet {
  Circle pool, goal;
  std::optional<Circle> old_goal;
  std::string name;  // arena_<n>
};

std::string Num(double v) { return fmt::format("{}", v); }

std::string ArenaKey(const ArenaSet& a) {
  std::string key = fmt::format("{} {} {}|{} {} {}", a.pool.x, a.pool.y,
                                a.pool.r, a.goal.x, a.goal.y, a.goal.r);
  if (a.old_goal) {
    key +=
        fmt::format("|{} {} {}", a.old_goal->x, a.old_goal->y, a.old_goal->r);
  }
  return key;
}

std::string RtrackCircle(const Circle& c) {
  return fmt::format("circle {} {} {}", Num(c.x), Num(c.y), Num(c.r));
}

// Rtrack's read_arena reads `key = value` lines (read.delim with sep "=",
// comment.char "#", white space stripped): no '#' or '=' in a value.
std::string RtrackArena(const ArenaSet& a) {
  std::string out =
      "# Rtrack arena description, written by `navlab export` (read by\n"
      "# Rtrack's read_arena: one key = value per line, # starts a comment).\n"
      "# Lengths in navlab world units; Rtrack normalises them to the pool\n"
      "# radius. goal is the platform site (also in a probe, without the\n"
      "# platform); old.goal the acquisition platform after a reversal.\n"
      "type = mwm\n"
      "time.units = s\n";
  out += "arena.bounds = " + RtrackCircle(a.pool) + "\n";
  out += "goal = " + RtrackCircle(a.goal) + "\n";
  if (a.old_goal) out += "old.goal = " + RtrackCircle(*a.old_goal) + "\n";
  return out;
}

std::string XY(double x, double y) {
  return fmt::format("{},{}", Num(x), Num(y));
}

// The values Pathfinder's main window takes (its "x,y" fields are split at
// the comma; diameters in the units of the tracks).
std::string PathfinderSettings(const ArenaSet& a) {
  std::string out = fmt::format(
      "# Pathfinder settings for the ezTrack track files in this folder,\n"
      "# written by `navlab export`. In Pathfinder choose ezTrack, open this\n"
      "# folder (File > Open Directory...) and enter these values in the main\n"
      "# window. Lengths are navlab world units, the units of the tracks.\n"
      "Goal Position (x,y): {}\n"
      "Goal Diameter: {}\n"
      "Maze Diameter: {}\n"
      "Maze Centre (x,y): {}\n",
      XY(a.goal.x, a.goal.y), Num(2 * a.goal.r), Num(2 * a.pool.r),
      XY(a.pool.x, a.pool.y));
  if (a.old_goal) {
    out += fmt::format(
        "# Reversal: the acquisition platform (the old goal) was at {}, "
        "diameter {}.\n",
        XY(a.old_goal->x, a.old_goal->y), Num(2 * a.old_goal->r));
  }
  return out;
}

// A file-name stem from a trial id: [A-Za-z0-9._-], anything else '_'.
std::string Slug(const std::string& id) {
  std::string out;
  for (char c : id) {
    const bool keep = std::isalnum(static_cast<unsigned char>(c)) || c == '.' ||
                      c == '_' || c == '-';
    out += keep ? c : '_';
  }
  return out;
}

// A user-factor column name Rtrack accepts (check_experiment:
// ^[a-zA-Z][a-zA-Z0-9_]*$, unique).
std::string FactorName(const std::string& key, std::set<std::string>& used) {
  std::string name;
  for (char c : key) {
    name += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
  }
  if (name.empty() || !std::isalpha(static_cast<unsigned char>(name[0]))) {
    name = "X" + name;
  }
  std::string unique = name;
  for (int i = 2; used.count(unique); ++i)
    unique = fmt::format("{}_{}", name, i);
  used.insert(unique);
  return unique;
}

struct Pose {
  int64_t step = 0;
  double x = 0.0, y = 0.0;
};

// One trial, checked and planned before anything is written.
struct TrialPlan {
  const TrialRow* row = nullptr;
  fs::path dir;
  bool usable = false;  // resolved.toml and episodes.csv were read
  ArenaInfo arena;
  std::vector<Episode> episodes;
  std::map<int64_t, size_t> by_episode;
  std::vector<size_t> arena_of;  // per episode, into the arena sets
  std::string stem;              // file-name stem of its tracks
};

struct Exported {
  size_t trial = 0, episode = 0;  // into plans, plan.episodes
  std::string name;               // the track file's name
};

class Exporter {
 public:
  explicit Exporter(const ExportOptions& options) : o_(options) {}

  ExportSummary Run() {
    Check();
    Plan();
    Write();
    return summary_;
  }

 private:
  void Check() {
    if (o_.trials_per_day < 1 || o_.trials_per_day > 1'000'000) {
      throw UsageError(
          fmt::format("--trials-per-day must be in [1, 1000000], got {}",
                      o_.trials_per_day));
    }
    if (!std::isfinite(o_.seconds_per_step) || o_.seconds_per_step <= 0 ||
        o_.seconds_per_step > 1e6) {
      throw UsageError(
          fmt::format("--seconds-per-step must be a number in (0, 1e6], got {}",
                      o_.seconds_per_step));
    }
    std::error_code ec;
    const fs::path& run = o_.run_dir;
    if (run.empty() || !fs::is_directory(run, ec)) {
      throw UsageError(fmt::format(
          "run folder {} {}\n  hint: name the folder `navlab run` wrote "
          "(the one holding trials.csv), e.g. navlab export runs/quickstart "
          "--format rtrack",
          run.string(),
          fs::exists(run, ec) ? "is not a folder" : "does not exist"));
    }
    if (!fs::is_regular_file(run / "trials.csv", ec)) {
      const bool trial = fs::exists(run / "resolved.toml", ec);
      throw UsageError(fmt::format(
          "{} holds no trials.csv, so it is not a `navlab run` output "
          "folder\n  hint: {}",
          run.string(),
          trial ? "it is a trial folder: name the run folder above it, the "
                  "one holding trials.csv"
                : "name the folder `navlab run` wrote (--out DIR, or "
                  "runs/<name>)"));
    }
  }

  void Plan() {
    trials_ = ReadTrialsCsv(o_.run_dir / "trials.csv");
    summary_.trials = static_cast<int64_t>(trials_.rows.size());
    std::map<std::string, size_t> arena_index;
    std::set<std::string> stems;
    std::error_code ec;
    for (const TrialRow& row : trials_.rows) {
      TrialPlan plan;
      plan.row = &row;
      plan.dir = o_.run_dir / fs::path(row.path).parent_path();
      const fs::path resolved = plan.dir / "resolved.toml";
      const fs::path episodes = plan.dir / "episodes.csv";
      if (!fs::is_regular_file(resolved, ec)) {
        Missing(row.id, std::nullopt,
                "no resolved.toml: the trial did not start", false);
      } else {
        plan.arena = ReadArena(resolved, o_.run_dir);
        CheckShape(plan.arena, row.id);
        if (!fs::is_regular_file(episodes, ec)) {
          Missing(row.id, std::nullopt,
                  "no episodes.csv: the trial did not run an episode", false);
        } else {
          plan.episodes = ReadEpisodes(episodes, o_.run_dir);
          plan.usable = true;
        }
      }
      for (size_t i = 0; i < plan.episodes.size(); ++i) {
        const Episode& e = plan.episodes[i];
        plan.by_episode[e.episode] = i;
        ArenaSet set{plan.arena.pool, e.platform, std::nullopt, ""};
        // A platform away from the acquisition site is a reversal: Rtrack
        // scores perseverance against the old goal.
        if (!Same(e.platform, plan.arena.platform, plan.arena.pool.r)) {
          set.old_goal = plan.arena.platform;
        }
        const std::string key = ArenaKey(set);
        auto [it, added] = arena_index.emplace(key, arenas_.size());
        if (added) {
          set.name = fmt::format("arena_{}", arenas_.size() + 1);
          arenas_.push_back(set);
        }
        plan.arena_of.push_back(it->second);
      }
      // Track names stay unique when two trial ids give the same slug.
      const std::string slug = Slug(row.id);
      plan.stem = slug;
      for (int n = 2; !stems.insert(plan.stem).second; ++n) {
        plan.stem = fmt::format("{}_{}", slug, n);
      }
      summary_.episodes += static_cast<int64_t>(plan.episodes.size());
      plans_.push_back(std::move(plan));
    }
    summary_.arenas = static_cast<int64_t>(arenas_.size());
  }

  void CheckShape(const ArenaInfo& arena, const std::string& trial) const {
    if (arena.shape == "circle") return;
    const std::string what =
        arena.shape == "square" ? "a square pool" : "a pool of unknown shape";
    if (o_.format == ExportFormat::kRtrack) {
      throw ConfigError(
          arena.shape_where, "arena.shape",
          fmt::format("trial \"{}\" has {}: Rtrack's water maze (type = mwm) "
                      "needs a circular pool (its read_arena stops with \"The "
                      "water maze pool must be circular.\"), and its square "
                      "arenas (type = oft, nor) have no goal",
                      trial, what),
          "export runs of a circular pool (e.g. circular_mwm) to Rtrack");
    }
    throw ConfigError(
        arena.shape_where, "arena.shape",
        fmt::format("trial \"{}\" has {}: Pathfinder's maze is a circle (its "
                    "settings take a maze centre and diameter)",
                    trial, what),
        "export runs of a circular pool (e.g. circular_mwm) to Pathfinder");
  }

  void Missing(const std::string& trial, std::optional<int64_t> episode,
               std::string reason, bool expected) {
    summary_.missing.push_back({trial, episode, std::move(reason), expected});
  }

  fs::path TrackPath(const TrialPlan& plan, size_t episode,
                     std::string* name) const {
    const Episode& e = plan.episodes[episode];
    const bool rtrack = o_.format == ExportFormat::kRtrack;
    *name = fmt::format("{}_e{:06}.{}", plan.stem, e.episode,
                        rtrack ? "tab" : "csv");
    if (rtrack) return fs::path("tracks") / *name;
    return fs::path("tracks") / arenas_[plan.arena_of[episode]].name / *name;
  }

  void Write() {
    run_folder::StagedFolderPolicy policy;
    policy.marker = run_folder::kExportMarker;
    policy.overwrite = o_.overwrite;
    policy.keep = {o_.run_dir};
    run_folder::StagedFolder staged(
        o_.output.empty()
            ? o_.run_dir / fmt::format("export_{}", ExportFormatName(o_.format))
            : o_.output,
        policy);
    out_ = staged.dir();
    summary_.output = staged.out();

    const bool rtrack = o_.format == ExportFormat::kRtrack;
    fs::create_directories(out_ / "tracks");
    if (rtrack) fs::create_directories(out_ / "arenas");
    for (const ArenaSet& a : arenas_) {
      if (rtrack) {
        WriteFileAtomic(out_ / "arenas" / (a.name + ".txt"), RtrackArena(a));
      } else {
        fs::create_directories(out_ / "tracks" / a.name);
        WriteFileAtomic(out_ / "tracks" / a.name / "settings.txt",
                        PathfinderSettings(a));
      }
    }
    for (size_t t = 0; t < plans_.size(); ++t) {
      if (plans_[t].usable) ExportTrial(t);
    }
    WriteFileAtomic(out_ / (rtrack ? "experiment.csv" : "index.csv"),
                    rtrack ? RtrackExperiment() : PathfinderIndex());
    std::string missing = "trial,episode,reason\n";
    for (const MissingTrack& m : summary_.missing) {
      missing += fmt::format("{},{},{}\n", CsvField(m.trial),
                             m.episode ? fmt::format("{}", *m.episode) : "",
                             CsvField(m.reason));
    }
    WriteFileAtomic(out_ / "missing_tracks.csv", missing);
    // Last: it lists the files, which --overwrite may then replace.
    WriteFileAtomic(out_ / run_folder::kExportMarker,
                    Marker(run_folder::ListFiles(out_)));
    staged.Commit();
  }

  // Streams the trial's trajectories.csv, one episode's poses at a time.
  void ExportTrial(size_t t) {
    TrialPlan& plan = plans_[t];
    const std::string& id = plan.row->id;
    const fs::path file = plan.dir / "trajectories.csv";
    const std::optional<int64_t> every = plan.arena.trajectory_every;
    std::set<int64_t> done;
    std::vector<std::pair<int64_t, std::string>> gaps;
    std::error_code ec;
    if (fs::is_regular_file(file, ec)) {
      CsvReader reader(file);
      const CsvColumns columns(reader,
                               "trajectories.csv is written by `navlab run`");
      const size_t episode = columns.Require("episode");
      const size_t step = columns.Require("step");
      const size_t x = columns.Require("x");
      const size_t y = columns.Require("y");
      std::vector<Pose> poses;
      std::optional<int64_t> current;
      SourceLocation started;
      auto flush = [&] {
        if (!current) return;
        if (!done.insert(*current).second) {
          throw ConfigError(started, "episode",
                            fmt::format("the poses of episode {} are split in "
                                        "two blocks",
                                        *current));
        }
        auto it = plan.by_episode.find(*current);
        if (it == plan.by_episode.end()) {
          gaps.emplace_back(*current,
                            "in trajectories.csv but not in episodes.csv: not "
                            "exported");
        } else if (poses.size() < 2) {
          gaps.emplace_back(*current,
                            fmt::format("{} pose(s); a track needs at least 2 "
                                        "(Rtrack drops shorter ones)",
                                        poses.size()));
        } else {
          WriteTrack(t, it->second, poses);
        }
        poses.clear();
      };
      std::vector<std::string> f;
      while (reader.Next(f)) {
        if (IsBlankRecord(f)) continue;
        columns.Check(reader, f);
        const int64_t ep = CsvInt(f[episode], reader, "episode");
        if (ep != current) {
          flush();
          current = ep;
          started = reader.Where();
        }
        Pose p{CsvInt(f[step], reader, "step"), CsvDouble(f[x], reader, "x"),
               CsvDouble(f[y], reader, "y")};
        if (!poses.empty() && p.step <= poses.back().step) {
          throw ConfigError(reader.Where(), "step",
                            fmt::format("step {} of episode {} follows step {}",
                                        p.step, ep, poses.back().step));
        }
        poses.push_back(p);
      }
      flush();
    }
    const bool have_file = fs::is_regular_file(file, ec);
    for (const Episode& e : plan.episodes) {
      if (done.count(e.episode)) continue;
      if (every && (*every == 0 || e.episode % *every != 0)) {
        gaps.emplace_back(
            e.episode, fmt::format("not recorded (experiment.trajectory_every "
                                   "= {})",
                                   *every));
      } else if (!have_file) {
        gaps.emplace_back(e.episode,
                          "no trajectories.csv: the trial did not finish, or "
                          "the file was removed");
      } else {
        gaps.emplace_back(e.episode,
                          every ? "recorded episodes are in trajectories.csv, "
                                  "but this one is not"
                                : "not in trajectories.csv");
      }
    }
    std::sort(gaps.begin(), gaps.end());
    for (auto& [episode, reason] : gaps) {
      const bool expected = reason.rfind("not recorded", 0) == 0;
      Missing(id, episode, std::move(reason), expected);
    }
  }

  void WriteTrack(size_t t, size_t episode, const std::vector<Pose>& poses) {
    std::string name;
    const fs::path rel = TrackPath(plans_[t], episode, &name);
    const double s = o_.seconds_per_step;
    std::string text;
    if (o_.format == ExportFormat::kRtrack) {
      // raw.tab: read.delim(header = TRUE), columns Time, X and Y; Time in
      // the arena's time.units (s).
      text = "Time\tX\tY\n";
      for (const Pose& p : poses) {
        text += fmt::format("{:.12g}\t{}\t{}\n",
                            static_cast<double>(p.step) * s, p.x, p.y);
      }
    } else {
      // ezTrack: Pathfinder finds the columns Frame, FPS, X and Y by name
      // and takes time = Frame / FPS.
      const std::string fps = fmt::format("{:.12g}", 1.0 / s);
      text = "Frame,FPS,X,Y\n";
      for (const Pose& p : poses) {
        text += fmt::format("{},{},{},{}\n", p.step, fps, p.x, p.y);
      }
    }
    WriteFileAtomic(out_ / rel, text);
    exported_.push_back({t, episode, name});
    ++summary_.tracks;
  }

  int64_t Day(const Episode& e) const {
    return e.index / o_.trials_per_day + 1;
  }
  int64_t TrialOfDay(const Episode& e) const {
    return e.index % o_.trials_per_day + 1;
  }

  std::string RtrackExperiment() {
    std::set<std::string> used = {"variant", "seed",  "env",
                                  "agent",   "phase", "episode"};
    factor_names_.clear();
    for (const std::string& k : trials_.sweep_keys) {
      factor_names_.push_back(FactorName(k, used));
    }
    std::string out =
        "_TrackID,_TargetID,_Day,_Trial,_Arena,_TrackFile,_TrackFileFormat,"
        "variant";
    for (const std::string& n : factor_names_) out += "," + n;
    out += ",seed,env,agent,phase,episode\n";
    for (const Exported& x : exported_) {
      const TrialPlan& plan = plans_[x.trial];
      const TrialRow& row = *plan.row;
      const Episode& e = plan.episodes[x.episode];
      std::string name;
      const fs::path rel = TrackPath(plan, x.episode, &name);
      out += fmt::format(
          "{},{},{},{},{},{},raw.tab,{}",
          CsvField(fs::path(name).stem().string()), CsvField(row.id), Day(e),
          TrialOfDay(e),
          CsvField("arenas/" + arenas_[plan.arena_of[x.episode]].name + ".txt"),
          CsvField(rel.generic_string()), CsvField(row.variant));
      for (const std::string& v : row.sweep) out += "," + CsvField(v);
      out += fmt::format(",{},{},{},{},{}\n", CsvField(row.seed),
                         CsvField(row.env), CsvField(row.agent),
                         CsvField(e.phase), e.episode);
    }
    return out;
  }

  std::string PathfinderIndex() const {
    std::string out = "name,track_file,settings,trial,variant";
    for (const std::string& k : trials_.sweep_keys) out += "," + CsvField(k);
    out +=
        ",seed,env,agent,phase,episode,day,trial_of_day,platform_present,"
        "goal_position,goal_diameter,maze_centre,maze_diameter\n";
    for (const Exported& x : exported_) {
      const TrialPlan& plan = plans_[x.trial];
      const TrialRow& row = *plan.row;
      const Episode& e = plan.episodes[x.episode];
      const ArenaSet& a = arenas_[plan.arena_of[x.episode]];
      std::string name;
      const fs::path rel = TrackPath(plan, x.episode, &name);
      out += fmt::format("{},{},{},{},{}", CsvField(name),
                         CsvField(rel.generic_string()),
                         CsvField("tracks/" + a.name + "/settings.txt"),
                         CsvField(row.id), CsvField(row.variant));
      for (const std::string& v : row.sweep) out += "," + CsvField(v);
      out += fmt::format(",{},{},{},{},{},{},{},{},{},{},{},{}\n",
                         CsvField(row.seed), CsvField(row.env),
                         CsvField(row.agent), CsvField(e.phase), e.episode,
                         Day(e), TrialOfDay(e), e.present ? 1 : 0,
                         CsvField(XY(a.goal.x, a.goal.y)), Num(2 * a.goal.r),
                         CsvField(XY(a.pool.x, a.pool.y)), Num(2 * a.pool.r));
    }
    return out;
  }

  // navlab_export.toml, listing `files` (and itself).
  std::string Marker(std::vector<std::string> files) const {
    auto quoted = [](const std::string& s) {
      return FormatValue(ParamValue(s));
    };
    std::error_code ec;
    const fs::path run = fs::absolute(o_.run_dir, ec);
    std::string out = fmt::format(
        "# Written by `navlab export`: this folder holds an export of a "
        "navlab\n"
        "# run, made of the files below; `navlab export --overwrite` and\n"
        "# `navlab run --overwrite` replace or delete only them.\n"
        "format = {}\n"
        "run = {}\n"
        "seconds_per_step = {}\n"
        "trials_per_day = {}\n",
        quoted(std::string(ExportFormatName(o_.format))),
        quoted((ec ? o_.run_dir : run).generic_string()),
        FormatValue(ParamValue(o_.seconds_per_step)), o_.trials_per_day);
    out +=
        fmt::format("tracks = {}\nepisodes_without_track = {}\narenas = {}\n",
                    summary_.tracks, summary_.missing.size(), summary_.arenas);
    files.push_back(run_folder::kExportMarker);
    std::sort(files.begin(), files.end());
    out += "files = [\n";
    for (const std::string& f : files) out += "  " + quoted(f) + ",\n";
    out += "]\n";
    if (o_.format == ExportFormat::kRtrack && !trials_.sweep_keys.empty()) {
      out +=
          "\n# experiment.csv's factor column of each sweep key\n[columns]\n";
      for (size_t i = 0; i < trials_.sweep_keys.size(); ++i) {
        out += fmt::format("{} = {}\n", quoted(trials_.sweep_keys[i]),
                           quoted(factor_names_[i]));
      }
    }
    return out;
  }

  const ExportOptions& o_;
  ExportSummary summary_;
  TrialsCsv trials_;
  std::vector<TrialPlan> plans_;
  std::vector<ArenaSet> arenas_;
  std::vector<Exported> exported_;
  std::vector<std::string> factor_names_;
  fs::path out_;
};

}  // namespace

std::optional<ExportFormat> ParseExportFormat(std::string_view name) {
  if (name == "rtrack") return ExportFormat::kRtrack;
  if (name == "pathfinder") return ExportFormat::kPathfinder;
  return std::nullopt;
}

std::string_view ExportFormatName(ExportFormat format) {
  return format == ExportFormat::kRtrack ? "rtrack" : "pathfinder";
}

ExportSummary RunExport(const ExportOptions& options) {
  return Exporter(options).Run();
}

std::string ExportReport(const ExportSummary& s) {
  std::string out = fmt::format(
      "export: {} track(s) of {} episode(s) in {} trial(s), {} arena(s); "
      "written to {}\n",
      s.tracks, s.episodes, s.trials, s.arenas, s.output.string());
  // Runs of consecutive episodes with the same trial and reason, one line each.
  int64_t expected = 0;
  for (size_t i = 0; i < s.missing.size();) {
    const MissingTrack& m = s.missing[i];
    if (m.expected) {
      ++expected;
      ++i;
      continue;
    }
    size_t j = i + 1;
    while (j < s.missing.size() && s.missing[j].trial == m.trial &&
           s.missing[j].reason == m.reason && !s.missing[j].expected &&
           m.episode && s.missing[j].episode &&
           *s.missing[j].episode == *s.missing[j - 1].episode + 1) {
      ++j;
    }
    std::string which;
    if (m.episode) {
      const int64_t last = *s.missing[j - 1].episode;
      which = last == *m.episode
                  ? fmt::format(", episode {}", last)
                  : fmt::format(", episodes {}-{}", *m.episode, last);
    }
    out +=
        fmt::format("  no track: trial {}{}: {}\n", m.trial, which, m.reason);
    i = j;
  }
  if (expected > 0) {
    out += fmt::format(
        "  {} episode(s) not recorded (experiment.trajectory_every)\n",
        expected);
  }
  if (!s.missing.empty()) {
    out += "  missing_tracks.csv lists every episode without a track\n";
  }
  return out;
}

}  // namespace navlab
