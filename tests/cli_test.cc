// End-to-end tests of the `navlab` command line, run in-process: bad input
// gives exit code 2 and a message naming file, line and key; runs write
// complete, deterministic outputs; nothing is written when a run is refused.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "cli.h"
#include "registry.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;

struct Result {
  int code;
  std::string out;
  std::string err;
};

Result Cli(std::vector<std::string> args) {
  std::ostringstream out, err;
  const int code = RunCli(args, out, err);
  return {code, out.str(), err.str()};
}

std::string Read(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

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
  for (const char* c : {"plugins", "describe", "validate", "run", "eval", "replay"}) {
    const Result r = Cli({c, "--help"});
    EXPECT_EQ(r.code, 0) << c;
    EXPECT_THAT(r.out, HasSubstr(std::string("usage: navlab ") + c));
  }
  EXPECT_EQ(Cli({"--help"}).code, 0);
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
  EXPECT_EQ(r.out, Read(golden));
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
  EXPECT_EQ(r.out, Read(golden));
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
  Write("bad.toml", Read(f) + "\n[sweep]\n\"env.platform_radiu\" = [0.5]\n");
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
  const std::string trials = Read(out / "trials.csv");
  EXPECT_EQ(Lines(trials), 3);
  EXPECT_THAT(trials, HasSubstr("\nseed_1,,1,circular_mwm,random,seed_1/episodes.csv\n"));
  for (const char* seed : {"seed_0", "seed_1"}) {
    const std::string episodes = Read(out / seed / "episodes.csv");
    EXPECT_EQ(Lines(episodes), 4) << "header + 3 episodes";
    EXPECT_THAT(episodes, HasSubstr("episode,steps,return,success"));
    const std::string resolved = Read(out / seed / "resolved.toml");
    // Every parameter is written, defaults included.
    EXPECT_THAT(resolved, AllOf(HasSubstr("radius = 10.0"),
                                HasSubstr("platform_radius = 0.75"),
                                HasSubstr("dynamics = \"paper-code\"")));
    // Episodes 0 and 2 have trajectories.
    const std::string traj = Read(out / seed / "trajectories.csv");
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
    EXPECT_EQ(Read(dir_ / "a" / file), Read(dir_ / "b" / file)) << file;
  }
  // Different seeds differ.
  EXPECT_NE(Read(dir_ / "a/seed_0/episodes.csv"), Read(dir_ / "a/seed_1/episodes.csv"));
}

// FNV-1a of a file's bytes.
uint64_t HashFile(const fs::path& p) {
  uint64_t h = 0xCBF29CE484222325ull;
  for (unsigned char c : Read(p)) {
    h ^= c;
    h *= 0x100000001B3ull;
  }
  return h;
}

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
    EXPECT_EQ(h, 0x4b822381e98d70e0ull) << "jobs " << jobs << ": hash is 0x" << std::hex << h;
  }
}

TEST_F(CliTest, ResolvedTomlRerunsTheTrialExactly) {
  ASSERT_EQ(Cli({"run", Small().string(), "--out", (dir_ / "a").string()}).code, 0);
  const Result r = Cli({"run", (dir_ / "a/seed_1/resolved.toml").string(), "--out",
                        (dir_ / "b").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Read(dir_ / "a/seed_1/episodes.csv"), Read(dir_ / "b/seed_1/episodes.csv"));
}

TEST_F(CliTest, ExistingOutputIsRefusedUnlessOverwrite) {
  const fs::path out = dir_ / "out";
  ASSERT_EQ(Cli({"run", Small().string(), "--out", out.string()}).code, 0);
  std::ofstream(out / "precious.txt") << "keep me";
  Result r = Cli({"run", Small().string(), "--out", out.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--overwrite"));
  EXPECT_EQ(Read(out / "precious.txt"), "keep me");
  r = Cli({"run", Small().string(), "--out", out.string(), "--overwrite"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_FALSE(fs::exists(out / "precious.txt"));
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
  EXPECT_THAT(r.err, HasSubstr("not a navlab output folder"));
  EXPECT_EQ(Read(notes / "thesis.txt"), "precious");

  const fs::path file = Write("results.txt", "data");
  r = Cli({"run", Small().string(), "--out", file.string(), "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(Read(file), "data");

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

TEST_F(CliTest, TrialsCsvIsValidCsvWithSeveralSweepKeys) {
  const fs::path f = Write("sweep.toml", Read(Small()) + R"(
[sweep]
"env.platform_radius" = [0.5]
"env.start" = ["boundary", "random"]
)");
  ASSERT_EQ(Cli({"run", f.string(), "--out", (dir_ / "out").string()}).code, 0);
  const std::string csv = Read(dir_ / "out/trials.csv");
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

}  // namespace
}  // namespace navlab
