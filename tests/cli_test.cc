// End-to-end tests of the `navlab` command line, run in-process: bad input
// gives exit code 2 and a message naming file, line and key; runs write
// complete, deterministic outputs; nothing is written when a run is refused.
#include "cli.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "navlab/random.h"
#include "registry.h"
#include "testing/cli_testing.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using Result = test_support::CliResult;
using test_support::Cli;
using test_support::ReadFile;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;

int Lines(const std::string& s) {
  return static_cast<int>(std::count(s.begin(), s.end(), '\n'));
}

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("navlab_cli_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path Write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    std::ofstream(p) << text;
    return p;
  }

  // A small valid experiment: 2 seeds x 3 episodes, random agent.
  fs::path Small(const std::string& extra = "") {
    return Write("small.toml", R"([experiment]
name = "small"
seeds = [0, 1]
episodes = 3
trajectory_every = 2

[env]
plugin = "circular_mwm"

[encoder]
plugin = "sightlines_raw"

[agent]
plugin = "random"
)" + extra);
  }

  fs::path dir_;
};

TEST_F(CliTest, HelpForEveryCommand) {
  for (const char* c : {"plugins", "describe", "validate", "run", "status", "report", "slurm",
                        "eval", "export", "replay", "bench"}) {
    const Result r = Cli({c, "--help"});
    EXPECT_EQ(r.code, 0) << c;
    EXPECT_THAT(r.out, HasSubstr(std::string("usage: navlab ") + c));
    // `navlab help COMMAND` prints the same
    const Result h = Cli({"help", c});
    EXPECT_EQ(h.code, 0) << c;
    EXPECT_EQ(h.out, r.out) << c;
  }
  EXPECT_EQ(Cli({"--help"}).code, 0);
  const Result main_help = Cli({"help"});
  EXPECT_EQ(main_help.code, 0);
  EXPECT_EQ(main_help.out, Cli({"--help"}).out);
  EXPECT_THAT(main_help.out, HasSubstr("commands:"));
}

TEST_F(CliTest, HelpForAnUnknownCommandIsAnError) {
  Result r = Cli({"help", "rn"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("did you mean `run`?"));
  r = Cli({"help", "run", "eval"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("navlab help takes one command"));
}

TEST_F(CliTest, UnknownCommandSuggestsTheNearest) {
  const Result r = Cli({"rn"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("did you mean `run`?"));
}

TEST_F(CliTest, PluginsListsEveryKindAndFilters) {
  Result r = Cli({"plugins"});
  EXPECT_EQ(r.code, 0);
  EXPECT_THAT(r.out, AllOf(HasSubstr("circular_mwm"), HasSubstr("random"),
                           HasSubstr("sightlines_raw")));
  r = Cli({"plugins", "--kind", "agent"});
  EXPECT_THAT(r.out, AllOf(HasSubstr("random"), Not(HasSubstr("circular_mwm"))));
  EXPECT_EQ(Cli({"plugins", "--kind", "robot"}).code, 2);
}

TEST_F(CliTest, DescribeMatchesTheGoldenFile) {
  // Regenerate with NAVLAB_UPDATE_GOLDEN=1 after a deliberate change.
  const fs::path golden =
      fs::path(NAVLAB_TEST_DATA_DIR) / "golden" / "describe_circular_mwm.txt";
  const Result r = Cli({"describe", "circular_mwm"});
  ASSERT_EQ(r.code, 0) << r.err;
  if (std::getenv("NAVLAB_UPDATE_GOLDEN")) {
    fs::create_directories(golden.parent_path());
    std::ofstream(golden) << r.out;
  }
  EXPECT_EQ(r.out, ReadFile(golden));
}

// An agent with per-phase parameters: the per-phase column, and the Markdown
// table the plugin READMEs hold.
TEST_F(CliTest, DescribeOfAnAgentMarksPerPhaseParameters) {
  // Regenerate with NAVLAB_UPDATE_GOLDEN=1 after a deliberate change.
  const fs::path golden = fs::path(NAVLAB_TEST_DATA_DIR) / "golden" / "describe_drqn.txt";
  const Result r = Cli({"describe", "drqn"});
  ASSERT_EQ(r.code, 0) << r.err;
  if (std::getenv("NAVLAB_UPDATE_GOLDEN")) {
    fs::create_directories(golden.parent_path());
    std::ofstream(golden) << r.out;
  }
  EXPECT_EQ(r.out, ReadFile(golden));
  EXPECT_THAT(r.out, HasSubstr("per-phase"));
  const Result md = Cli({"describe", "drqn", "--markdown"});
  ASSERT_EQ(md.code, 0) << md.err;
  EXPECT_THAT(md.out, HasSubstr("| `lr` | float | `0.0001` | - | [0, 1] | yes | Adam learning rate. |\n"));
  EXPECT_THAT(md.out, HasSubstr("| `gamma` | float | `0.99` | - | [0, 1] | - | Discount factor. |\n"));
  // a plugin without per-phase parameters has no such column
  EXPECT_THAT(Cli({"describe", "random", "--markdown"}).out, Not(HasSubstr("per-phase")));
  EXPECT_EQ(Cli({"describe", "drqn", "--markdwn"}).code, 2);
}

TEST_F(CliTest, DescribeUnknownPluginIsAnError) {
  const Result r = Cli({"describe", "circular_mvm"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("did you mean `circular_mwm`?"));
}

TEST_F(CliTest, ValidateAcceptsAGoodFile) {
  const Result r = Cli({"validate", Small().string()});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("2 trial(s)"), HasSubstr("seed_0"),
                           HasSubstr("seed_1")));
}

TEST_F(CliTest, EveryShippedExperimentValidates) {
  for (const auto& entry :
       fs::recursive_directory_iterator(fs::path(NAVLAB_SOURCE_DIR) / "experiments")) {
    if (entry.path().extension() != ".toml") continue;
    const Result r = Cli({"validate", entry.path().string()});
    EXPECT_EQ(r.code, 0) << entry.path() << "\n" << r.err;
  }
}

TEST_F(CliTest, UnknownPluginParameterNamesFileLineAndSuggests) {
  const fs::path f = Small("");
  Write("bad.toml", ReadFile(f) + "\n[sweep]\n\"env.platform_radiu\" = [0.5]\n");
  const Result r = Cli({"validate", (dir_ / "bad.toml").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("bad.toml:17:"), HasSubstr("platform_radiu"),
                           HasSubstr("did you mean `platform_radius`?")));
}

TEST_F(CliTest, UnknownParameterInAPluginTable) {
  const fs::path f = Write("bad.toml", R"([experiment]
name = "bad"
[env]
plugin = "circular_mwm"
radios = 12.0
[agent]
plugin = "random"
)");
  const Result r = Cli({"run", f.string(), "--out", (dir_ / "out").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("bad.toml:5:"), HasSubstr("`radios`"),
                           HasSubstr("did you mean `radius`?")));
  EXPECT_FALSE(fs::exists(dir_ / "out")) << "a refused run wrote files";
}

TEST_F(CliTest, OutOfRangeValueIsRejectedWithItsLocation) {
  const fs::path f = Small();
  const Result r = Cli({"validate", f.string(), "--set", "env.platform_radius=-1"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("platform_radius"), HasSubstr("out of range")));
}

TEST_F(CliTest, UnknownPluginIsRejected) {
  const Result r =
      Cli({"validate", Small().string(), "--set", "agent.plugin=\"randum\""});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("did you mean `random`?"));
}

TEST_F(CliTest, TomlSyntaxErrorHasALine) {
  const fs::path f = Write("syntax.toml", "[experiment]\nname = \"x\nseeds = [0]\n");
  const Result r = Cli({"validate", f.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("syntax.toml:2"));
}

TEST_F(CliTest, RunWritesCompleteOutputs) {
  const fs::path out = dir_ / "out";
  const Result r = Cli({"run", Small().string(), "--out", out.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(out / "experiment.toml"));
  const std::string trials = ReadFile(out / "trials.csv");
  EXPECT_EQ(Lines(trials), 3);
  EXPECT_THAT(trials, HasSubstr("\nseed_1,,1,circular_mwm,random,seed_1/episodes.csv\n"));
  for (const char* seed : {"seed_0", "seed_1"}) {
    const std::string episodes = ReadFile(out / seed / "episodes.csv");
    EXPECT_EQ(Lines(episodes), 4) << "header + 3 episodes";
    EXPECT_THAT(episodes, HasSubstr("episode,phase,steps,return,success"));
    const std::string resolved = ReadFile(out / seed / "resolved.toml");
    // Every parameter is written, defaults included.
    EXPECT_THAT(resolved, AllOf(HasSubstr("radius = 10.0"),
                                HasSubstr("platform_radius = 0.75"),
                                HasSubstr("dynamics = \"paper-code\"")));
    // Episodes 0 and 2 have trajectories.
    const std::string traj = ReadFile(out / seed / "trajectories.csv");
    EXPECT_THAT(traj, AllOf(HasSubstr("episode,step,x,y,heading,action,reward"),
                            HasSubstr("\n0,0,"), HasSubstr("\n2,0,"),
                            Not(HasSubstr("\n1,0,"))));
  }
  // No temporary file is left behind.
  for (const auto& e : fs::recursive_directory_iterator(out)) {
    EXPECT_NE(e.path().extension(), ".tmp") << e.path();
  }
}

TEST_F(CliTest, SameFileAndSeedGiveIdenticalResultsWhateverTheJobs) {
  const fs::path f = Small();
  ASSERT_EQ(Cli({"run", f.string(), "--out", (dir_ / "a").string(), "--jobs", "1"}).code, 0);
  ASSERT_EQ(Cli({"run", f.string(), "--out", (dir_ / "b").string(), "--jobs", "2"}).code, 0);
  for (const char* file : {"seed_0/episodes.csv", "seed_1/episodes.csv",
                           "seed_1/trajectories.csv", "seed_1/resolved.toml"}) {
    EXPECT_EQ(ReadFile(dir_ / "a" / file), ReadFile(dir_ / "b" / file)) << file;
  }
  // Different seeds differ.
  EXPECT_NE(ReadFile(dir_ / "a/seed_0/episodes.csv"), ReadFile(dir_ / "a/seed_1/episodes.csv"));
}

// FNV-1a of a file's bytes.
uint64_t HashFile(const fs::path& p) { return HashName(ReadFile(p)); }

// Box2D-style determinism check: a fixed experiment's outputs hash to a
// committed constant, with one and two jobs. A change in any environment,
// encoder, agent or seed derivation that alters results shows up here; if
// the change is deliberate, update the constant (the failure prints it).
TEST_F(CliTest, OutputsHashToTheCommittedConstant) {
  const fs::path f = Write("hash.toml", R"([experiment]
name = "hash"
seeds = [0, 1, 2]
episodes = 4
trajectory_every = 1
[env]
plugin = "circular_mwm"
[[encoder]]
plugin = "sightlines_normalized"
[[encoder]]
plugin = "previous_action"
[agent]
plugin = "random"
[[variant]]
name = "circle"
[[variant]]
name = "square"
env.plugin = "square_mwm"
env.dynamics = "standard"
)");
  for (const char* jobs : {"1", "2"}) {
    const fs::path out = dir_ / (std::string("jobs") + jobs);
    ASSERT_EQ(Cli({"run", f.string(), "--out", out.string(), "--jobs", jobs}).code, 0);
    uint64_t h = 0;
    for (const char* v : {"circle", "square"}) {
      for (const char* s : {"seed_0", "seed_1", "seed_2"}) {
        h = h * 31 + HashFile(out / v / s / "episodes.csv");
        h = h * 31 + HashFile(out / v / s / "trajectories.csv");
      }
    }
    EXPECT_EQ(h, 0x288abe15716dc36full) << "jobs " << jobs << ": hash is 0x" << std::hex << h;
  }
}

TEST_F(CliTest, ResolvedTomlRerunsTheTrialExactly) {
  ASSERT_EQ(Cli({"run", Small().string(), "--out", (dir_ / "a").string()}).code, 0);
  const Result r = Cli({"run", (dir_ / "a/seed_1/resolved.toml").string(), "--out",
                        (dir_ / "b").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(ReadFile(dir_ / "a/seed_1/episodes.csv"), ReadFile(dir_ / "b/seed_1/episodes.csv"));
}

TEST_F(CliTest, ExistingOutputIsRefusedUnlessOverwrite) {
  const fs::path out = dir_ / "out";
  ASSERT_EQ(Cli({"run", Small().string(), "--out", out.string()}).code, 0);
  std::ofstream(out / "precious.txt") << "keep me";
  Result r = Cli({"run", Small().string(), "--out", out.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--overwrite"));
  EXPECT_EQ(ReadFile(out / "precious.txt"), "keep me");
  // --overwrite deletes only what navlab wrote: refused while the folder
  // holds a file of the user's, nothing deleted
  r = Cli({"run", Small().string(), "--out", out.string(), "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("precious.txt"));
  EXPECT_EQ(ReadFile(out / "precious.txt"), "keep me");
  EXPECT_TRUE(fs::exists(out / "seed_0/episodes.csv"));
  fs::remove(out / "precious.txt");
  r = Cli({"run", Small().string(), "--out", out.string(), "--overwrite"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(out / "seed_0/episodes.csv"));
}

TEST_F(CliTest, ReplayPrintsTheResetRowThenOneRowPerAction) {
  const Result r = Cli({"replay", "circular_mwm", "--actions", "3,3,1,2,0"});
  ASSERT_EQ(r.code, 0) << r.err;
  std::istringstream in(r.out);
  std::string header, row0;
  std::getline(in, header);
  std::getline(in, row0);
  EXPECT_EQ(header.rfind("step,action,reward,terminated,truncated,x,y,heading,o0,", 0), 0u);
  EXPECT_THAT(header, HasSubstr(",o23"));
  EXPECT_EQ(row0.rfind("0,-1,0,0,0,", 0), 0u) << row0;
  EXPECT_EQ(Lines(r.out), 1 + 1 + 5);
}

TEST_F(CliTest, ReplayStopsAtTheEpisodeEnd) {
  // A 3-step time limit: paper-code ends on the 3rd call.
  const Result r = Cli({"replay", "circular_mwm", "--set", "max_steps=3",
                        "--actions", "0,0,0,0,0"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Lines(r.out), 1 + 1 + 3);
  EXPECT_THAT(r.err, HasSubstr("2 more ignored"));
}

TEST_F(CliTest, ReplayRejectsBadActions) {
  Result r = Cli({"replay", "circular_mwm", "--actions", "3,7"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("action 2"));
  r = Cli({"replay", "circular_mwm", "--set", "radiuss=3", "--actions", "3"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("did you mean `radius`?"));
}

TEST_F(CliTest, ReplayReadsActionsFromAFile) {
  const fs::path f = Write("actions.txt", "3 3\n1\n");
  const Result r = Cli({"replay", "circular_mwm", "--actions", "@" + f.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Lines(r.out), 1 + 1 + 3);
}

TEST_F(CliTest, PluginPathAddsFoldersAndReportsBrokenFiles) {
  const std::string broken = NAVLAB_BINARY_DIR "/test_plugins";
  Result r = Cli({"--plugin-path", broken + "/throwing", "plugins", "--kind", "env"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("throwing"), HasSubstr("circular_mwm")));
  r = Cli({"plugins", "--verbose", "--plugin-path", broken + "/bad_api"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("skipped:"), HasSubstr("API version")));
  r = Cli({"--plugin-path", broken + "/duplicate", "plugins"});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr("two plugins named `duplicate`"));
  r = Cli({"--plugin-path", broken + "/no_such_folder", "plugins"});
  EXPECT_EQ(r.code, 2);
}

TEST_F(CliTest, AThrowingPluginFailsTheRunWithItsName) {
  const std::string broken = NAVLAB_BINARY_DIR "/test_plugins/throwing";
  const fs::path f = Write("t.toml", "[experiment]\nname = \"t\"\n[env]\nplugin = "
                                     "\"throwing\"\n[agent]\nplugin = \"random\"\n");
  const Result r = Cli({"--plugin-path", broken, "run", f.string(), "--out",
                        (dir_ / "out").string()});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, AllOf(HasSubstr("`throwing`"), HasSubstr("the factory exploded")));
  EXPECT_FALSE(fs::exists(dir_ / "out"));
}

// One folder of plugin files that would each stop every command if the host
// opened them carelessly: a static constructor calling abort(), one
// segfaulting, `navlab_plugin` exported as a variable, a symlink loop (made
// here), and a dangling symlink.
class BrokenPluginFolderTest : public CliTest {
 protected:
  void SetUp() override {
    CliTest::SetUp();
    folder_ = dir_ / "plugins";
    fs::create_directories(folder_);
    const fs::path built = NAVLAB_BINARY_DIR "/test_plugins";
    for (const char* name :
         {"abort_at_load", "segfault_at_load", "data_entry"}) {
      const std::string file = std::string("navlab_env_") + name + ".so";
      fs::create_symlink(built / name / file, folder_ / file);
    }
    fs::create_symlink("navlab_env_loop.so", folder_ / "navlab_env_loop.so");
    fs::create_symlink("gone.so", folder_ / "navlab_env_gone.so");
  }

  // `args` after --plugin-path FOLDER.
  Result With(std::vector<std::string> args) {
    args.insert(args.begin(), {"--plugin-path", folder_.string()});
    return Cli(args);
  }

  std::string File(const std::string& name) const {
    return (folder_ / ("navlab_env_" + name + ".so")).string();
  }

  fs::path folder_;
};

TEST_F(BrokenPluginFolderTest, PluginsListsTheRestAndWarnsNamingEachFile) {
  const Result r = With({"plugins"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("circular_mwm"), HasSubstr("random")));
  EXPECT_THAT(
      r.err,
      AllOf(
          HasSubstr("warning: plugin file " + File("abort_at_load") +
                    " skipped: it crashed while being loaded (signal SIGABRT"),
          HasSubstr("warning: plugin file " + File("segfault_at_load") +
                    " skipped: "),
          HasSubstr(
              "warning: plugin file " + File("data_entry") +
              " skipped: its entry point `navlab_plugin` is a data symbol"),
          HasSubstr("warning: plugin file " + File("loop") +
                    " skipped: it is a symlink loop"),
          HasSubstr("warning: plugin file " + File("gone") +
                    " skipped: it is a dangling symlink")));
  EXPECT_EQ(Lines(r.err), 5) << r.err;
  // --verbose lists them with the hint
  const Result v = With({"plugins", "--verbose"});
  ASSERT_EQ(v.code, 0) << v.err;
  EXPECT_THAT(v.out,
              AllOf(HasSubstr("skipped: plugin " + File("abort_at_load") +
                              " refused: it crashed"),
                    HasSubstr("static constructor")));
  EXPECT_EQ(With({"describe", "circular_mwm"}).code, 0);
}

TEST_F(BrokenPluginFolderTest, CommandsThatDoNotNeedThemWork) {
  // Only the plugins an experiment names are opened, so the crashing files
  // are never touched; the folder's entries that are no files are reported.
  Result r = With({"validate", Small().string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, AllOf(HasSubstr("warning: plugin file " + File("loop") +
                                     " skipped: it is a symlink loop"),
                           Not(HasSubstr("abort_at_load"))));
  r = With({"run", Small().string(), "--out", (dir_ / "out").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr(File("loop")));
  EXPECT_TRUE(fs::exists(dir_ / "out/seed_1/episodes.csv"));
  r = With({"eval", (dir_ / "out/seed_0").string(), "--episodes", "1"});
  ASSERT_EQ(r.code, 0) << r.err;
  r = With({"replay", "circular_mwm", "--actions", "3,3"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Lines(r.out), 1 + 1 + 2);
}

TEST_F(BrokenPluginFolderTest,
       AnExperimentNamingOneExitsTwoNamingTheFileAndWhy) {
  const std::map<std::string, std::string> reasons = {
      {"abort_at_load", "it crashed while being loaded (signal SIGABRT"},
      {"segfault_at_load", "while being loaded"},
      {"data_entry", "is a data symbol"},
      {"loop", "it is a symlink loop"},
      {"gone", "dangling symlink"}};
  for (const auto& [name, reason] : reasons) {
    SCOPED_TRACE(name);
    const fs::path f = Small();
    Result r = With({"validate", f.string(), "--set", "env.plugin=" + name});
    EXPECT_EQ(r.code, 2);
    EXPECT_THAT(r.err,
                AllOf(HasSubstr("env plugin `" + name +
                                "` cannot be loaded from " + File(name) + ": "),
                      HasSubstr(reason), HasSubstr("\n  hint: ")));
    const fs::path out = dir_ / ("out_" + name);
    r = With({"run", f.string(), "--set", "env.plugin=" + name, "--out",
              out.string()});
    EXPECT_EQ(r.code, 2);
    EXPECT_THAT(r.err, AllOf(HasSubstr(File(name)), HasSubstr(reason)));
    EXPECT_FALSE(fs::exists(out));
    r = With({"replay", name, "--actions", "0"});
    EXPECT_EQ(r.code, 2);
    EXPECT_THAT(r.err, HasSubstr(File(name)));
  }
}

// Regressions from review: each of these once crashed, deleted data or wrote
// a broken file.

TEST_F(CliTest, APluginsOwnParameterCheckExitsTwoWithoutCrashing) {
  // The plugin throws ConfigError from its constructor; the exception must
  // survive the plugin library being released.
  const Result r = Cli({"validate", Small().string(), "--set", "agent.plugin=oracle",
                        "--set", "agent.heading_tolerance=0"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("heading_tolerance"));
}

TEST_F(CliTest, OverwriteOnlyReplacesANavlabOutputFolder) {
  const fs::path notes = dir_ / "notes";
  fs::create_directories(notes);
  std::ofstream(notes / "thesis.txt") << "precious";
  Result r = Cli({"run", Small().string(), "--out", notes.string(), "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("not a navlab run folder"));
  EXPECT_EQ(ReadFile(notes / "thesis.txt"), "precious");

  const fs::path file = Write("results.txt", "data");
  r = Cli({"run", Small().string(), "--out", file.string(), "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(ReadFile(file), "data");

  // A navlab output folder that contains the working folder is refused.
  const fs::path out = dir_ / "out";
  ASSERT_EQ(Cli({"run", Small().string(), "--out", out.string()}).code, 0);
  const fs::path cwd = fs::current_path();
  fs::current_path(out);
  r = Cli({"run", Small().string(), "--out", ".", "--overwrite"});
  fs::current_path(cwd);
  EXPECT_EQ(r.code, 2);
  EXPECT_TRUE(fs::exists(out / "experiment.toml"));
}

TEST_F(CliTest, VariantNamesOfNavlabsOwnFilesAreRefusedBeforeAnythingIsWritten) {
  for (const std::string name : {"trials.csv", "experiment.toml", "report",
                                 "export_rtrack", ".navlab", ".x"}) {
    const fs::path f =
        Small("[[variant]]\nname = \"" + name + "\"\n[[variant]]\nname = \"b\"\n");
    const fs::path out = dir_ / "out";
    for (const char* command : {"validate", "run"}) {
      const Result r = Cli({command, f.string(), "--out", out.string()});
      EXPECT_EQ(r.code, 2) << command << " " << name;
      EXPECT_THAT(r.err, AllOf(HasSubstr("small.toml:16:8:"),
                               HasSubstr("variant name \"" + name + "\" is taken")))
          << name;
      EXPECT_FALSE(fs::exists(out)) << command << " " << name;
    }
  }
}

TEST_F(CliTest, AnEmptyOutputFolderNameIsRefusedNotTakenForTheDefault) {
  const std::string small = Small().string();
  const fs::path cwd = fs::current_path();
  fs::current_path(dir_);
  const std::vector<std::vector<std::string>> cases = {
      {"run", small, "--out", ""},        {"run", small, "--out="},
      {"validate", small, "--out", ""},   {"slurm", small, "--out", ""},
      {"eval", "trial", "--out", ""},     {"eval", "trial", "--output", ""},
      {"export", "run", "--out", ""},     {"report", "run", "--out", ""}};
  for (const auto& args : cases) {
    const Result r = Cli(args);
    EXPECT_EQ(r.code, 2) << args[0];
    EXPECT_THAT(r.err, HasSubstr("needs a folder name")) << args[0];
  }
  const bool wrote = fs::exists(dir_ / "runs");
  fs::current_path(cwd);
  EXPECT_FALSE(wrote);
  // and in the file
  const fs::path f = Write("empty.toml", R"([experiment]
name = "empty"
output = ""
[env]
plugin = "circular_mwm"
[agent]
plugin = "random"
)");
  const Result r = Cli({"validate", f.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("empty.toml:3:"),
                           HasSubstr("`experiment.output` is empty")));
}

TEST_F(CliTest, PhasesAreIndexedByNumberInOverrides) {
  const fs::path phased = Write("phased.toml", R"([experiment]
name = "phased"
[env]
plugin = "circular_mwm"
[agent]
plugin = "random"
[[phase]]
name = "acq"
episodes = 2
)");
  Result r = Cli({"validate", phased.string(), "--set", "phase.acq.episodes=3"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("keys: acq"), HasSubstr("numbered from 0")));
  r = Cli({"validate", phased.string(), "--set", "phase.0.episodes=3"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("3 episodes each"));
  r = Cli({"validate", Small().string(), "--set", "phase.0.episodes=3"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("no [[phase]] list to index"));
}

TEST_F(CliTest, ValidateGivesTheRangeOfASweptEpisodeCount) {
  const Result r = Cli({"validate",
                        Small("[sweep]\n\"experiment.episodes\" = [3, 4]\n")
                            .string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("4 trial(s), 3 to 4 episodes per trial"));
}

TEST_F(CliTest, CountsAndPathsOfOptionsAreChecked) {
  for (const char* n : {"0", "1025", "4294967297"}) {
    for (const char* option : {"--jobs", "--threads"}) {
      const Result r = Cli({"run", Small().string(), option, n});
      EXPECT_EQ(r.code, 2) << option << " " << n;
      EXPECT_THAT(r.err, HasSubstr("must be between 1 and 1024")) << n;
    }
  }
  const fs::path file = Write("plugins.txt", "");
  Result r = Cli({"--plugin-path", file.string(), "plugins"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("is not a folder"));
  r = Cli({"status", (dir_ / "nowhere").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("does not exist"));
  r = Cli({"run", Small().string(), "--set"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("hint: --set VALUE or --set=VALUE"));
}

TEST_F(CliTest, TrialsCsvIsValidCsvWithSeveralSweepKeys) {
  const fs::path f = Write("sweep.toml", ReadFile(Small()) + R"(
[sweep]
"env.platform_radius" = [0.5]
"env.start" = ["boundary", "random"]
)");
  ASSERT_EQ(Cli({"run", f.string(), "--out", (dir_ / "out").string()}).code, 0);
  const std::string csv = ReadFile(dir_ / "out/trials.csv");
  EXPECT_THAT(csv, HasSubstr("trial,variant,env.platform_radius,env.start,seed"));
  EXPECT_THAT(csv, HasSubstr("\"env.platform_radius=0.5,env.start=random/seed_1\",,0.5,random,1,"));
}

TEST_F(CliTest, NonFiniteAndHugeValuesAreRejected) {
  EXPECT_EQ(Cli({"validate", Small().string(), "--set", "env.radius=inf"}).code, 2);
  const Result r = Cli({"validate", Small().string(), "--set",
                        "experiment.episodes=4294967297"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("at most"));
}

TEST_F(CliTest, ReplayRejectsAFolderAsActionsFile) {
  EXPECT_EQ(Cli({"replay", "circular_mwm", "--actions", "@" + dir_.string()}).code, 2);
}

// --- protocol phases ------------------------------------------------------------

// acquisition, a probe without the platform, a reversal to the opposite side
constexpr const char* kPhases = R"([experiment]
name = "phases"
seeds = [0]
trajectory_every = 1
[env]
plugin = "circular_mwm"
platform_polar = [0.5, 3.0]
max_steps = 60
[encoder]
plugin = "sightlines_raw"
[agent]
plugin = "random"
[[phase]]
name = "acquisition"
episodes = 3
[[phase]]
name = "probe"
episodes = 2
learn = false
env.platform_present = false
env.max_steps = 30
[[phase]]
name = "reversal"
episodes = 2
env.platform_rotation = 3.141592653589793
env.start = "sequence"
)";

// The rows of a CSV file as fields (no quoting needed in these tests).
std::vector<std::vector<std::string>> CsvRows(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::stringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    std::vector<std::string> fields;
    std::stringstream cells(line);
    std::string cell;
    while (std::getline(cells, cell, ',')) fields.push_back(cell);
    if (!line.empty() && line.back() == ',') fields.emplace_back();
    rows.push_back(std::move(fields));
  }
  return rows;
}

size_t Column(const std::vector<std::string>& header, const std::string& name) {
  const auto it = std::find(header.begin(), header.end(), name);
  EXPECT_NE(it, header.end()) << name;
  return static_cast<size_t>(it - header.begin());
}

TEST_F(CliTest, PhasesRunInOrderWithTheirOverrides) {
  const fs::path out = dir_ / "out";
  const Result r = Cli({"run", Write("phases.toml", kPhases).string(), "--out",
                        out.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  const auto rows = CsvRows(ReadFile(out / "seed_0/episodes.csv"));
  ASSERT_EQ(rows.size(), 8u) << "header + 3 + 2 + 2 episodes";
  const auto& h = rows[0];
  const std::vector<std::string> phases = {"acquisition", "acquisition",
                                           "acquisition", "probe", "probe",
                                           "reversal", "reversal"};
  const double x = 3.0 * std::cos(0.5), y = 3.0 * std::sin(0.5);
  for (size_t k = 1; k < rows.size(); ++k) {
    const auto& row = rows[k];
    SCOPED_TRACE(k);
    EXPECT_EQ(row[Column(h, "episode")], std::to_string(k - 1));
    EXPECT_EQ(row[Column(h, "phase")], phases[k - 1]);
    const bool probe = phases[k - 1] == "probe";
    const bool reversal = phases[k - 1] == "reversal";
    EXPECT_EQ(row[Column(h, "platform_present")], probe ? "0" : "1");
    EXPECT_NEAR(std::stod(row[Column(h, "platform_x")]), reversal ? -x : x, 1e-12);
    EXPECT_NEAR(std::stod(row[Column(h, "platform_y")]), reversal ? -y : y, 1e-12);
    if (probe) {
      // nothing ends a probe but its own step limit
      EXPECT_EQ(row[Column(h, "steps")], "30");
      EXPECT_EQ(row[Column(h, "success")], "0");
    }
    // the measures are there, quadrants taken about the acquisition site
    const double target = std::stod(row[Column(h, "target_quadrant_share")]);
    EXPECT_GE(target, 0.0);
    EXPECT_LE(target, 1.0);
    EXPECT_FALSE(row[Column(h, "strategy")].empty());
  }
  const std::string resolved = ReadFile(out / "seed_0/resolved.toml");
  EXPECT_THAT(resolved,
              AllOf(HasSubstr("[[phase]]\nname = \"probe\"\nepisodes = 2\n"
                              "learn = false\n"),
                    HasSubstr("env.platform_present = false"),
                    HasSubstr("[arena]\nshape = \"circle\"\ncentre = [0.0, 0.0]\n"
                              "radius = 10.0\n"),
                    HasSubstr("episodes = 7\n")));
  // resolved.toml reruns the phases exactly
  const Result again = Cli({"run", (out / "seed_0/resolved.toml").string(),
                            "--out", (dir_ / "again").string()});
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_EQ(ReadFile(out / "seed_0/episodes.csv"),
            ReadFile(dir_ / "again/seed_0/episodes.csv"));
  EXPECT_EQ(ReadFile(out / "seed_0/trajectories.csv"),
            ReadFile(dir_ / "again/seed_0/trajectories.csv"));
}

TEST_F(CliTest, AFrozenPhaseLearnsNothing) {
  // The same acquisition with and without a frozen probe after it: the
  // saved network is the same, byte for byte.
  const std::string base = R"([experiment]
name = "frozen"
seeds = [3]
[env]
plugin = "circular_mwm"
radius = 5.0
platform_max_distance = 2.0
max_steps = 80
[encoder]
plugin = "sightlines_normalized"
[agent]
plugin = "dtqn"
preset = "tiny"
[[phase]]
name = "acquisition"
episodes = 4
)";
  const std::string probe = R"([[phase]]
name = "probe"
episodes = 3
learn = false
env.platform_present = false
)";
  ASSERT_EQ(Cli({"run", Write("a.toml", base).string(), "--out",
                 (dir_ / "a").string()}).code, 0);
  const Result r = Cli({"run", Write("b.toml", base + probe).string(), "--out",
                        (dir_ / "b").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(HashFile(dir_ / "a/seed_3/model.safetensors"),
            HashFile(dir_ / "b/seed_3/model.safetensors"));
  // and the acquisition did learn: its network is not the initial one
  const auto rows = CsvRows(ReadFile(dir_ / "b/seed_3/episodes.csv"));
  const size_t updates = Column(rows[0], "updates");
  double learned = 0;
  for (size_t k = 1; k <= 4; ++k) learned += std::stod(rows[k][updates]);
  EXPECT_GT(learned, 0.0);
  for (size_t k = 5; k <= 7; ++k) EXPECT_EQ(rows[k][updates], "0") << k;
}

TEST_F(CliTest, BadPhasesNameTheirFileLineAndKey) {
  const std::string head = R"([experiment]
name = "bad"
[env]
plugin = "circular_mwm"
[agent]
plugin = "dtqn"
preset = "tiny"
)";
  struct Case {
    std::string phases;
    std::vector<std::string> expected;
  };
  const std::vector<Case> cases = {
      {"[[phase]]\nname = \"a\"\nepisodes = 2\nlern = false\n",
       {"bad.toml:11:", "`lern`", "did you mean `learn`?"}},
      {"[[phase]]\nname = \"a\"\n", {"bad.toml:8:", "has no `episodes`"}},
      {"[[phase]]\nepisodes = 2\n", {"bad.toml:8:", "has no `name`"}},
      {"[[phase]]\nname = \"a\"\nepisodes = 2\n[[phase]]\nname = \"a\"\n"
       "episodes = 1\n",
       {"bad.toml:12:", "duplicate phase name"}},
      {"[[phase]]\nname = \"a\"\nepisodes = 2\nenv.platform_radius = \"big\"\n",
       {"bad.toml:11:", "platform_radius"}},
      {"[[phase]]\nname = \"a\"\nepisodes = 2\nenv.plugin = \"square_mwm\"\n",
       {"bad.toml:11:", "cannot change the plugin"}},
      {"[[phase]]\nname = \"a\"\nepisodes = 2\nagent.context_length = 4\n",
       {"bad.toml:11:", "phase.0.agent.context_length",
        "cannot change between phases", "per-phase parameters of `dtqn`"}},
      {"[[phase]]\nname = \"a\"\nepisodes = 2\n[[phase]]\nname = \"b\"\n"
       "episodes = 2\nenv.num_sight_lines = 4\n",
       {"bad.toml:11:", "phase \"b\"", "not the agent's inputs"}},
      // a check of several parameters that only a phase's override fails
      {"[[phase]]\nname = \"a\"\nepisodes = 2\n[[phase]]\nname = \"b\"\n"
       "episodes = 2\nenv.radius = 3\n",
       {"bad.toml:14:", "exceeds", "in phase \"b\", which sets env.radius"}},
  };
  for (const Case& c : cases) {
    const fs::path f = Write("bad.toml", head + c.phases);
    const Result r = Cli({"validate", f.string()});
    EXPECT_EQ(r.code, 2) << c.phases;
    for (const std::string& e : c.expected) {
      EXPECT_THAT(r.err, HasSubstr(e)) << c.phases;
    }
  }
  // a base file's count gives way to the phases of the file that extends it
  Write("base.toml", R"([experiment]
name = "base"
episodes = 500
[env]
plugin = "circular_mwm"
[agent]
plugin = "random"
)");
  const Result child = Cli(
      {"validate", Write("child.toml", "extends = \"base.toml\"\n[[phase]]\n"
                                       "name = \"a\"\nepisodes = 7\n").string()});
  EXPECT_EQ(child.code, 0) << child.err;
  EXPECT_THAT(child.out, HasSubstr("7 episodes each"));
  // experiment.episodes must agree with the phases
  const Result r = Cli({"validate",
                        Write("bad.toml", head + "[[phase]]\nname = \"a\"\n"
                                                 "episodes = 2\n").string(),
                        "--set", "experiment.episodes=5"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("the phases add up to 2"));
}

TEST_F(CliTest, EvalRunsAPhasesEnvironmentAndEndsTraceRowsWithTheFinalPose) {
  const fs::path out = dir_ / "out";
  ASSERT_EQ(Cli({"run", Write("phases.toml", kPhases).string(), "--out",
                 out.string()}).code, 0);
  const Result r = Cli({"eval", (out / "seed_0").string(), "--episodes", "2",
                        "--phase", "probe"});
  ASSERT_EQ(r.code, 0) << r.err;
  const auto rows = CsvRows(ReadFile(out / "seed_0/eval/episodes.csv"));
  ASSERT_EQ(rows.size(), 3u);
  for (size_t k = 1; k < 3; ++k) {
    EXPECT_EQ(rows[k][Column(rows[0], "phase")], "probe");
    EXPECT_EQ(rows[k][Column(rows[0], "steps")], "30");
  }
  const auto trace = CsvRows(ReadFile(out / "seed_0/eval/trace.csv"));
  // 30 decisions and the final pose per episode
  ASSERT_EQ(trace.size(), 1u + 2u * 31u);
  const auto& last = trace[31];
  EXPECT_EQ(last[0], "0");
  EXPECT_EQ(last[1], "30");
  EXPECT_EQ(last[5], "-1");
  EXPECT_EQ(last.size(), trace[0].size());
  EXPECT_EQ(Cli({"eval", (out / "seed_0").string(), "--phase", "prob",
                 "--overwrite"}).code, 2);
}

}  // namespace
}  // namespace navlab
