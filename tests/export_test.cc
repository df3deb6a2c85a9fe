// Tests of `navlab export` (track_export.h). A small run folder is built by
// hand (two trials; acquisition, probe and reversal phases; recorded
// episodes missing), exported to both formats, and the files are read back
// with readers written here from the tools' own rules, not from navlab's
// writer:
//   Rtrack 2.x  read_arena: read.delim(sep = "=", comment.char = "#",
//               strip.white = TRUE), arena.bounds / goal / old.goal are
//               "circle X Y R"; read_path("raw.tab"): read.delim(header =
//               TRUE) with columns Time, X, Y, then (x - cx) / r and
//               signif(., 4); read_experiment / check_experiment: read.csv
//               with the columns _TrackID, _TargetID, _Day, _Trial, _Arena,
//               _TrackFile, _TrackFileFormat, user columns matching
//               ^[a-zA-Z][a-zA-Z0-9_]*$, paths relative to the CSV's folder.
//   Pathfinder  saveFileAsExperiment("eztrack"): every *.csv under the opened
//               folder is a track; columns FPS, Frame, X, Y found by name,
//               time = Frame / FPS; the settings' "x,y" fields split at ",".
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include "cli.h"
#include "navlab/error.h"
#include "track_export.h"
#include "testing/cli_testing.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using Result = test_support::CliResult;
using test_support::Cli;
using test_support::ReadFile;
using ::testing::AllOf;
using ::testing::HasSubstr;

// --- independent readers -----------------------------------------------------

void Write(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

// RFC 4180, as R's read.csv and Python's csv.reader read it.
std::vector<std::vector<std::string>> ParseCsv(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::vector<std::string> row;
  std::string field;
  bool quoted = false, any = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    any = true;
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') {
        field += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        field += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      row.push_back(field);
      field.clear();
    } else if (c == '\n') {
      row.push_back(field);
      rows.push_back(row);
      row.clear();
      field.clear();
      any = false;
    } else if (c != '\r') {
      field += c;
    }
  }
  if (any) {
    row.push_back(field);
    rows.push_back(row);
  }
  return rows;
}

// A CSV file as header + rows of name -> value.
struct Table {
  std::vector<std::string> header;
  std::vector<std::map<std::string, std::string>> rows;
};

Table ReadTable(const fs::path& p) {
  const auto rows = ParseCsv(ReadFile(p));
  Table t;
  if (rows.empty()) return t;
  t.header = rows[0];
  for (size_t i = 1; i < rows.size(); ++i) {
    EXPECT_EQ(rows[i].size(), t.header.size()) << p << " row " << i;
    std::map<std::string, std::string> m;
    for (size_t j = 0; j < rows[i].size() && j < t.header.size(); ++j) {
      m[t.header[j]] = rows[i][j];
    }
    t.rows.push_back(m);
  }
  return t;
}

std::string Trim(std::string s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

std::vector<std::string> SplitWhite(const std::string& s) {
  std::istringstream in(s);
  std::vector<std::string> out;
  for (std::string w; in >> w;) out.push_back(w);
  return out;
}

struct Circle {
  double x, y, r;
};

// Rtrack's read_arena: `key = value` lines, "#" to the end of a line is a
// comment, blank lines skipped, white space around key and value stripped.
std::map<std::string, std::string> ReadRtrackArena(const fs::path& p) {
  std::map<std::string, std::string> out;
  std::istringstream in(ReadFile(p));
  for (std::string line; std::getline(in, line);) {
    line = Trim(line.substr(0, line.find('#')));
    if (line.empty()) continue;
    const size_t eq = line.find('=');
    EXPECT_NE(eq, std::string::npos) << line;
    EXPECT_EQ(line.find('=', eq + 1), std::string::npos)
        << "one = per line: " << line;
    const std::string key = Trim(line.substr(0, eq));
    EXPECT_FALSE(out.count(key)) << "duplicate key " << key;
    out[key] = Trim(line.substr(eq + 1));
  }
  for (const char* k : {"type", "time.units", "arena.bounds"}) {
    EXPECT_TRUE(out.count(k)) << p << " lacks " << k;
  }
  return out;
}

// "circle X Y R", as check_experiment accepts it (4 tokens, 3 numbers).
Circle RtrackCircle(const std::string& value) {
  const auto t = SplitWhite(value);
  EXPECT_EQ(t.size(), 4u) << value;
  if (t.size() != 4) return {0, 0, 0};
  EXPECT_EQ(t[0], "circle");
  return {std::stod(t[1]), std::stod(t[2]), std::stod(t[3])};
}

struct Sample {
  double t, x, y;
};

// raw.tab: tab-separated with the header Time, X, Y.
std::vector<Sample> ReadRawTab(const fs::path& p) {
  std::istringstream in(ReadFile(p));
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "Time\tX\tY") << p;
  std::vector<Sample> out;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::istringstream l(line);
    for (std::string x; std::getline(l, x, '\t');) f.push_back(x);
    EXPECT_EQ(f.size(), 3u) << line;
    if (f.size() == 3)
      out.push_back({std::stod(f[0]), std::stod(f[1]), std::stod(f[2])});
  }
  return out;
}

// R's signif(v, 4): what read_path keeps of a normalised value.
double Signif4(double v) {
  if (v == 0) return 0;
  const double f = std::pow(10.0, 3 - std::floor(std::log10(std::abs(v))));
  return std::round(v * f) / f;
}

// Pathfinder's settings lines "Label: value".
std::map<std::string, std::string> ReadSettings(const fs::path& p) {
  std::map<std::string, std::string> out;
  std::istringstream in(ReadFile(p));
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    const size_t colon = line.find(": ");
    EXPECT_NE(colon, std::string::npos) << line;
    out[line.substr(0, colon)] = line.substr(colon + 2);
  }
  return out;
}

std::pair<double, double> SplitXY(const std::string& v) {
  const size_t comma = v.find(',');
  EXPECT_NE(comma, std::string::npos) << v;
  return {std::stod(v.substr(0, comma)), std::stod(v.substr(comma + 1))};
}

// --- the run folder ----------------------------------------------------------

constexpr double kCx = 0.5, kCy = -0.25, kR = 10.0;
constexpr Circle kP{1.5, -2.0, 0.75};  // acquisition platform
constexpr Circle kQ{2 * kCx - kP.x, 2 * kCy - kP.y,
                    kP.r};  // reversal: opposite
constexpr int kEpisodes = 10;

std::string Phase(int e) {
  return e < 6 ? "acquisition" : e == 6 ? "probe" : "reversal";
}
int Steps(int e) { return 4 + e % 3; }
double PoseX(int e, int s) { return kCx + 7.123456789 * std::sin(0.7 * s + e); }
double PoseY(int e, int s) {
  return kCy + 6.54321987 * std::cos(0.3 * s + 2 * e);
}

const std::vector<std::string> kTrials = {"dtqn/env.platform_seed=3/seed_0",
                                          "dtqn/env.platform_seed=3/seed_1"};
// Trial 0 records every episode but lost episode 4; trial 1 records every
// second one and lost episode 4 too.
const std::vector<int> kEvery = {1, 2};
bool Recorded(int trial, int e) { return e % kEvery[trial] == 0 && e != 4; }

class ExportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        fs::temp_directory_path() /
        ("navlab_export_" +
         std::string(
             ::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    run_ = dir_ / "run";
    std::string trials =
        "trial,variant,env.platform_seed,env.label,seed,env,agent,path\n";
    for (size_t t = 0; t < kTrials.size(); ++t) {
      trials += fmt::format(
          "{},dtqn,3,\"x,y\",{},circular_mwm,dtqn,{}/episodes.csv\n",
          kTrials[t], t, kTrials[t]);
      WriteTrial(static_cast<int>(t));
    }
    Write(run_ / "trials.csv", trials);
    Write(run_ / "experiment.toml", "[experiment]\nname = \"x\"\n");
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path Trial(int t) const { return run_ / kTrials[t]; }

  void WriteTrial(int t) {
    Write(Trial(t) / "resolved.toml", Resolved(t, "circle", true));
    std::string episodes =
        "episode,phase,steps,return,success,terminated,truncated,collisions,"
        "path_length,platform_x,platform_y,platform_radius,platform_present,"
        "q_mean\n";
    std::string traj = "episode,step,x,y,heading,action,reward\n";
    for (int e = 0; e < kEpisodes; ++e) {
      const Circle& p = Phase(e) == "reversal" ? kQ : kP;
      episodes += fmt::format("{},{},{},0.5,1,1,0,0,3.25,{},{},{},{},0.1\n", e,
                              Phase(e), Steps(e), p.x, p.y, p.r,
                              Phase(e) == "probe" ? 0 : 1);
      if (!Recorded(t, e)) continue;
      for (int s = 0; s <= Steps(e); ++s) {
        traj += fmt::format("{},{},{},{},0.1,{},0\n", e, s, PoseX(e, s),
                            PoseY(e, s), s == 0 ? -1 : 1);
      }
    }
    Write(Trial(t) / "episodes.csv", episodes);
    Write(Trial(t) / "trajectories.csv", traj);
  }

  static std::string Resolved(int t, const std::string& shape, bool arena) {
    std::string out = fmt::format(
        "[experiment]\nname = \"x\"\nseeds = [{}]\nepisodes = {}\n"
        "trajectory_every = {}\n\n[env]\nplugin = \"circular_mwm\"\n",
        t, kEpisodes, kEvery[t]);
    if (arena) {
      out += fmt::format(
          "\n[arena]\nshape = \"{}\"\ncentre = [{}, {}]\nradius = {}\n"
          "step_length = 1.0\nplatform = [{}, {}]\nplatform_radius = {}\n",
          shape, kCx, kCy, kR, kP.x, kP.y, kP.r);
    }
    return out;
  }

  ExportOptions Options(ExportFormat f) const {
    ExportOptions o;
    o.run_dir = run_;
    o.format = f;
    o.trials_per_day = 3;
    o.seconds_per_step = 0.5;
    return o;
  }

  fs::path dir_, run_;
};

ConfigError ExpectConfigError(const ExportOptions& o) {
  try {
    RunExport(o);
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.ExitCode(), 2);
    return e;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not a ConfigError: " << e.what();
  }
  ADD_FAILURE() << "no error";
  return ConfigError({}, "", "");
}

std::string ExpectUsageError(const ExportOptions& o) {
  try {
    RunExport(o);
  } catch (const UsageError& e) {
    EXPECT_EQ(e.ExitCode(), 2);
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not a UsageError: " << e.what();
  }
  ADD_FAILURE() << "no error";
  return "";
}

// --- Rtrack ------------------------------------------------------------------

TEST_F(ExportTest, RtrackFilesReadBackAsRtrackReadsThem) {
  const ExportSummary s = RunExport(Options(ExportFormat::kRtrack));
  const fs::path out = run_ / "export_rtrack";
  EXPECT_EQ(s.output, out);
  EXPECT_EQ(s.trials, 2);
  EXPECT_EQ(s.episodes, 2 * kEpisodes);
  EXPECT_EQ(s.tracks, 9 + 4);
  EXPECT_TRUE(fs::exists(out / "navlab_export.toml"));

  const Table exp = ReadTable(out / "experiment.csv");
  // read_experiment's csv / csv2 sniff: more than 4 columns is csv.
  EXPECT_GT(exp.header.size(), 4u);
  const std::vector<std::string> required = {
      "_TrackID",   "_TargetID",       "_Day", "_Trial", "_Arena",
      "_TrackFile", "_TrackFileFormat"};
  for (const auto& c : required) {
    EXPECT_EQ(std::count(exp.header.begin(), exp.header.end(), c), 1) << c;
  }
  // check_experiment's rule for user columns.
  const std::regex user("^[a-zA-Z][a-zA-Z0-9_]*$");
  std::set<std::string> users;
  for (const auto& c : exp.header) {
    if (c[0] == '_') continue;
    EXPECT_TRUE(std::regex_match(c, user)) << c;
    EXPECT_TRUE(users.insert(c).second) << c;
  }
  for (const char* f : {"variant", "seed", "phase", "agent", "episode",
                        "env_platform_seed", "env_label"}) {
    EXPECT_TRUE(users.count(f)) << f;
  }
  ASSERT_EQ(exp.rows.size(), 13u);
  std::set<std::string> ids;
  for (const auto& row : exp.rows) {
    EXPECT_TRUE(ids.insert(row.at("_TrackID")).second);
    const int t = row.at("_TargetID") == kTrials[0] ? 0 : 1;
    EXPECT_EQ(row.at("_TargetID"), kTrials[t]);
    const int e = std::stoi(row.at("episode"));
    EXPECT_TRUE(Recorded(t, e)) << t << " " << e;
    EXPECT_EQ(row.at("phase"), Phase(e));
    EXPECT_EQ(row.at("seed"), std::to_string(t));
    EXPECT_EQ(row.at("env_label"), "x,y");
    EXPECT_EQ(row.at("env_platform_seed"), "3");
    // 3 trials a day, counted over the trial's episodes.
    EXPECT_EQ(row.at("_Day"), std::to_string(e / 3 + 1)) << e;
    EXPECT_EQ(row.at("_Trial"), std::to_string(e % 3 + 1)) << e;
    EXPECT_EQ(row.at("_TrackFileFormat"), "raw.tab");

    // Paths are relative to the experiment file's folder (project.dir and
    // data.dir by default).
    const auto arena = ReadRtrackArena(out / row.at("_Arena"));
    EXPECT_EQ(arena.at("type"), "mwm");
    EXPECT_EQ(arena.at("time.units"), "s");
    const Circle pool = RtrackCircle(arena.at("arena.bounds"));
    EXPECT_EQ(pool.x, kCx);
    EXPECT_EQ(pool.y, kCy);
    EXPECT_EQ(pool.r, kR);
    const Circle goal = RtrackCircle(arena.at("goal"));
    const Circle want = Phase(e) == "reversal" ? kQ : kP;
    EXPECT_EQ(goal.x, want.x);
    EXPECT_EQ(goal.y, want.y);
    EXPECT_EQ(goal.r, want.r);
    // old.goal only after the reversal, and there the acquisition platform.
    EXPECT_EQ(arena.count("old.goal") == 1, Phase(e) == "reversal") << e;
    if (arena.count("old.goal")) {
      const Circle old = RtrackCircle(arena.at("old.goal"));
      EXPECT_EQ(old.x, kP.x);
      EXPECT_EQ(old.y, kP.y);
    }

    const auto samples = ReadRawTab(out / row.at("_TrackFile"));
    ASSERT_EQ(samples.size(), static_cast<size_t>(Steps(e) + 1));
    for (int k = 0; k < static_cast<int>(samples.size()); ++k) {
      // What Rtrack keeps: normalised to the pool, 4 significant digits.
      EXPECT_EQ(Signif4((samples[k].x - pool.x) / pool.r),
                Signif4((PoseX(e, k) - kCx) / kR));
      EXPECT_EQ(Signif4((samples[k].y - pool.y) / pool.r),
                Signif4((PoseY(e, k) - kCy) / kR));
      EXPECT_DOUBLE_EQ(samples[k].t, 0.5 * k);
      // And navlab writes them exactly.
      EXPECT_EQ(samples[k].x, PoseX(e, k));
    }
  }
  // One arena file per distinct pool / goal / old goal: acquisition and
  // probe share one, the reversal has its own.
  EXPECT_EQ(s.arenas, 2);
  int files = 0;
  for (const auto& f : fs::directory_iterator(out / "arenas"))
    files += f.is_regular_file();
  EXPECT_EQ(files, 2);
}

TEST_F(ExportTest, EpisodesWithoutATrackAreReportedAndListed) {
  const ExportSummary s = RunExport(Options(ExportFormat::kRtrack));
  std::vector<std::string> unexpected;
  int expected = 0;
  for (const MissingTrack& m : s.missing) {
    ASSERT_TRUE(m.episode);
    if (m.expected) {
      ++expected;
      EXPECT_EQ(m.trial, kTrials[1]);
      EXPECT_EQ(*m.episode % 2, 1);
      EXPECT_THAT(m.reason, HasSubstr("trajectory_every = 2"));
    } else {
      unexpected.push_back(fmt::format("{} {}", m.trial, *m.episode));
    }
  }
  EXPECT_EQ(expected, 5);
  EXPECT_EQ(unexpected,
            (std::vector<std::string>{kTrials[0] + " 4", kTrials[1] + " 4"}));
  const Table missing =
      ReadTable(run_ / "export_rtrack" / "missing_tracks.csv");
  EXPECT_EQ(missing.header,
            (std::vector<std::string>{"trial", "episode", "reason"}));
  EXPECT_EQ(missing.rows.size(), s.missing.size());
  const std::string report = ExportReport(s);
  EXPECT_THAT(report, HasSubstr(fmt::format("no track: trial {}, episode 4",
                                            kTrials[0])));
  EXPECT_THAT(report, HasSubstr("5 episode(s) not recorded"));
}

TEST_F(ExportTest, IncompleteTrialsAreReportedAndTheRestExported) {
  fs::remove(Trial(1) / "episodes.csv");
  fs::remove(Trial(0) / "trajectories.csv");
  Write(Trial(1) / "resolved.toml", Resolved(1, "circle", true));
  const ExportSummary s = RunExport(Options(ExportFormat::kRtrack));
  EXPECT_EQ(s.tracks, 0);
  ASSERT_FALSE(s.missing.empty());
  EXPECT_THAT(ExportReport(s),
              HasSubstr(fmt::format(
                  "trial {}, episodes 0-9: no trajectories.csv", kTrials[0])));
  EXPECT_THAT(ExportReport(s),
              HasSubstr(fmt::format("trial {}: no episodes.csv", kTrials[1])));
  EXPECT_EQ(ReadTable(run_ / "export_rtrack" / "experiment.csv").rows.size(),
            0u);
}

// --- Pathfinder --------------------------------------------------------------

TEST_F(ExportTest, PathfinderFilesReadBackAsPathfinderReadsThem) {
  const ExportSummary s = RunExport(Options(ExportFormat::kPathfinder));
  const fs::path out = run_ / "export_pathfinder";
  EXPECT_EQ(s.tracks, 13);
  const Table index = ReadTable(out / "index.csv");
  ASSERT_EQ(index.rows.size(), 13u);
  std::set<std::string> listed;
  for (const auto& row : index.rows) {
    const fs::path track = out / row.at("track_file");
    listed.insert(fs::weakly_canonical(track).string());
    // Pathfinder names a trial by the file's base name.
    EXPECT_EQ(row.at("name"), track.filename().string());
    const int t = row.at("trial") == kTrials[0] ? 0 : 1;
    const int e = std::stoi(row.at("episode"));
    EXPECT_TRUE(Recorded(t, e));
    EXPECT_EQ(row.at("phase"), Phase(e));
    EXPECT_EQ(row.at("day"), std::to_string(e / 3 + 1));
    EXPECT_EQ(row.at("trial_of_day"), std::to_string(e % 3 + 1));
    EXPECT_EQ(row.at("env.label"), "x,y");
    EXPECT_EQ(row.at("platform_present"), Phase(e) == "probe" ? "0" : "1");
    // The settings of the track's folder, in the form the main window takes.
    EXPECT_EQ(fs::path(row.at("settings")).parent_path(),
              fs::path(row.at("track_file")).parent_path());
    const auto settings = ReadSettings(out / row.at("settings"));
    const Circle want = Phase(e) == "reversal" ? kQ : kP;
    EXPECT_EQ(SplitXY(settings.at("Goal Position (x,y)")),
              std::make_pair(want.x, want.y));
    EXPECT_EQ(std::stod(settings.at("Goal Diameter")), 2 * want.r);
    EXPECT_EQ(std::stod(settings.at("Maze Diameter")), 2 * kR);
    EXPECT_EQ(SplitXY(settings.at("Maze Centre (x,y)")),
              std::make_pair(kCx, kCy));
    EXPECT_EQ(row.at("goal_position"), settings.at("Goal Position (x,y)"));

    // ezTrack: columns by name, time = Frame / FPS.
    const auto rows = ParseCsv(ReadFile(track));
    ASSERT_EQ(rows.size(), static_cast<size_t>(Steps(e) + 2));
    const auto& h = rows[0];
    auto col = [&](const char* name) {
      return static_cast<size_t>(std::find(h.begin(), h.end(), name) -
                                 h.begin());
    };
    const size_t fps = col("FPS"), frame = col("Frame"), x = col("X"),
                 y = col("Y");
    ASSERT_LT(std::max({fps, frame, x, y}), h.size());
    for (size_t k = 1; k < rows.size(); ++k) {
      const int step = static_cast<int>(k - 1);
      EXPECT_NEAR(std::stod(rows[k][frame]) / std::stod(rows[k][fps]),
                  0.5 * step, 1e-12);
      EXPECT_EQ(std::stod(rows[k][x]), PoseX(e, step));
      EXPECT_EQ(std::stod(rows[k][y]), PoseY(e, step));
    }
  }
  // Pathfinder's "Open Directory" reads every *.csv below the folder as a
  // track: under tracks/ there is nothing else.
  std::set<std::string> found;
  for (const auto& f : fs::recursive_directory_iterator(out / "tracks")) {
    if (f.path().extension() == ".csv") {
      found.insert(fs::weakly_canonical(f.path()).string());
    }
  }
  EXPECT_EQ(found, listed);
  EXPECT_EQ(s.arenas, 2);
}

// --- refusals ----------------------------------------------------------------

TEST_F(ExportTest, NotARunFolderIsRefused) {
  ExportOptions o = Options(ExportFormat::kRtrack);
  o.run_dir = dir_ / "nothing";
  EXPECT_THAT(ExpectUsageError(o), HasSubstr("does not exist"));
  o.run_dir = Trial(0);
  EXPECT_THAT(ExpectUsageError(o), HasSubstr("it is a trial folder"));
  fs::create_directories(dir_ / "empty");
  o.run_dir = dir_ / "empty";
  EXPECT_THAT(ExpectUsageError(o),
              HasSubstr("not a `navlab run` output folder"));
  EXPECT_FALSE(fs::exists(dir_ / "empty" / "export_rtrack"));
}

TEST_F(ExportTest, AnOldRunWithoutArenaNamesTheFileAndTheKey) {
  Write(Trial(1) / "resolved.toml", Resolved(1, "circle", false));
  const ConfigError e = ExpectConfigError(Options(ExportFormat::kRtrack));
  EXPECT_EQ(e.key(), "arena");
  EXPECT_EQ(e.where().file, (Trial(1) / "resolved.toml").string());
  EXPECT_THAT(e.what(), HasSubstr("no [arena] table"));
  EXPECT_THAT(e.hint(), HasSubstr("navlab run"));
  EXPECT_FALSE(fs::exists(run_ / "export_rtrack"));  // nothing written

  std::string partial = Resolved(1, "circle", true);
  partial.replace(partial.find("radius = 10"), 11, "");
  Write(Trial(1) / "resolved.toml", partial);
  EXPECT_EQ(ExpectConfigError(Options(ExportFormat::kPathfinder)).key(),
            "arena.radius");
}

TEST_F(ExportTest, OldEpisodesCsvWithoutPlatformColumnsIsRefused) {
  Write(Trial(0) / "episodes.csv", "episode,phase,steps\n0,main,3\n");
  const ConfigError e = ExpectConfigError(Options(ExportFormat::kRtrack));
  EXPECT_EQ(e.key(), "platform_x");
  EXPECT_EQ(e.where().file, (Trial(0) / "episodes.csv").string());
}

TEST_F(ExportTest, ASquarePoolIsRefusedForBothTools) {
  Write(Trial(0) / "resolved.toml", Resolved(0, "square", true));
  const ConfigError r = ExpectConfigError(Options(ExportFormat::kRtrack));
  EXPECT_EQ(r.key(), "arena.shape");
  EXPECT_THAT(r.what(), HasSubstr("The water maze pool must be circular."));
  EXPECT_GT(r.where().line, 0);
  EXPECT_THAT(ExpectConfigError(Options(ExportFormat::kPathfinder)).what(),
              HasSubstr("Pathfinder's maze is a circle"));
}

TEST_F(ExportTest, BadNumbersAreRefused) {
  ExportOptions o = Options(ExportFormat::kRtrack);
  o.trials_per_day = 0;
  EXPECT_THAT(ExpectUsageError(o), HasSubstr("--trials-per-day"));
  o = Options(ExportFormat::kRtrack);
  o.seconds_per_step = -1;
  EXPECT_THAT(ExpectUsageError(o), HasSubstr("--seconds-per-step"));
  Write(Trial(0) / "trajectories.csv",
        "episode,step,x,y,heading,action,reward\n0,0,abc,1,0,-1,0\n");
  const ConfigError e = ExpectConfigError(Options(ExportFormat::kRtrack));
  EXPECT_EQ(e.key(), "x");
  EXPECT_EQ(e.where().line, 2);
}

TEST_F(ExportTest, OverwriteReplacesOnlyAnExportFolder) {
  ExportOptions o = Options(ExportFormat::kRtrack);
  o.output = dir_ / "mine";
  Write(o.output / "notes.txt", "not navlab's");
  EXPECT_THAT(ExpectUsageError(o), HasSubstr("not empty"));
  o.overwrite = true;
  EXPECT_THAT(ExpectUsageError(o),
              HasSubstr("not made by navlab export (no navlab_export.toml)"));
  EXPECT_EQ(ReadFile(o.output / "notes.txt"), "not navlab's");

  // The run folder itself is never replaced.
  o.output = run_;
  EXPECT_THAT(ExpectUsageError(o), HasSubstr("refuses to replace"));
  EXPECT_TRUE(fs::exists(run_ / "trials.csv"));

  // An earlier export is: without --overwrite refused, with it replaced.
  o = Options(ExportFormat::kRtrack);
  RunExport(o);
  EXPECT_THAT(ExpectUsageError(o), HasSubstr("--overwrite"));
  o.overwrite = true;
  o.format = ExportFormat::kPathfinder;
  o.output = run_ / "export_rtrack";
  RunExport(o);
  EXPECT_TRUE(fs::exists(o.output / "index.csv"));
  EXPECT_FALSE(fs::exists(o.output / "experiment.csv"));

  // Only what the marker lists: a file of the user's added to an export is
  // kept, and so is the export.
  Write(o.output / "tracks" / "analysis.R", "mine");
  EXPECT_THAT(ExpectUsageError(o), AllOf(HasSubstr("navlab did not write"),
                                         HasSubstr("tracks/analysis.R")));
  EXPECT_EQ(ReadFile(o.output / "tracks" / "analysis.R"), "mine");
  EXPECT_TRUE(fs::exists(o.output / "index.csv"));
  // and the marker lists every file the export wrote, itself included
  const std::string marker = ReadFile(o.output / "navlab_export.toml");
  EXPECT_THAT(marker, AllOf(HasSubstr("  \"index.csv\",\n"),
                            HasSubstr("  \"navlab_export.toml\",\n"),
                            HasSubstr("  \"missing_tracks.csv\",\n")));

  // An export of a navlab whose marker did not list the files yet is
  // replaced by the names such an export wrote.
  fs::remove(o.output / "tracks" / "analysis.R");
  const size_t files = marker.find("files = [");
  ASSERT_NE(files, std::string::npos);
  Write(o.output / "navlab_export.toml",
        marker.substr(0, files) + marker.substr(marker.find("]\n", files) + 2));
  o.format = ExportFormat::kRtrack;
  RunExport(o);
  EXPECT_TRUE(fs::exists(o.output / "experiment.csv"));
  EXPECT_FALSE(fs::exists(o.output / "index.csv"));
}

// --- the command line --------------------------------------------------------

TEST_F(ExportTest, CommandLine) {
  Result r = Cli(
      {"export", run_.string(), "--format", "rtrack", "--trials-per-day", "3"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out,
              HasSubstr("export: 13 track(s) of 20 episode(s) in 2 trial(s)"));
  EXPECT_THAT(r.out,
              HasSubstr("no track: trial " + kTrials[0] + ", episode 4"));
  EXPECT_EQ(
      ReadTable(run_ / "export_rtrack" / "experiment.csv").rows[4].at("_Day"),
      "2");

  r = Cli({"export", run_.string(), "--format", "excel"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--format must be rtrack or pathfinder"));
  r = Cli({"export", run_.string(), "--format=pathfinder", "--seconds-per-step",
           "fast"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--seconds-per-step"));
  r = Cli({"export", run_.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--format"));
  r = Cli({"export", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_THAT(r.out, HasSubstr("usage: navlab export"));
}

// The same through the built host, as a user runs it.
TEST_F(ExportTest, TheNavlabBinaryExports) {
  const fs::path navlab = fs::path(NAVLAB_BINARY_DIR) / "bin" / "navlab";
  if (!fs::exists(navlab)) GTEST_SKIP() << navlab << " is not built";
  const fs::path log = dir_ / "log.txt";
  auto run = [&](const std::string& args) {
    const int status =
        std::system(fmt::format("'{}' export {} >'{}' 2>&1", navlab.string(),
                                args, log.string())
                        .c_str());
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  };
  EXPECT_EQ(run(fmt::format("'{}' --format pathfinder --seconds-per-step 0.25",
                            run_.string())),
            0)
      << ReadFile(log);
  EXPECT_THAT(ReadFile(log), HasSubstr("13 track(s)"));
  EXPECT_EQ(ReadTable(run_ / "export_pathfinder" / "index.csv").rows.size(),
            13u);
  EXPECT_EQ(
      run(fmt::format("'{}' --format pathfinder", (dir_ / "nothing").string())),
      2);
  EXPECT_THAT(ReadFile(log), HasSubstr("does not exist"));
}

}  // namespace
}  // namespace navlab
