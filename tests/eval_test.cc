// End-to-end tests of checkpoints (experiment.checkpoint_every) and of
// `navlab eval`, run in-process: a trial is trained with `navlab run`, then
// evaluated from its folder. The checkpoint_probe test agent
// (test_plugins/checkpoint_probe.cc) makes saved and loaded state visible.
#include "eval.h"

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <toml++/toml.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "cli.h"
#include "navlab/safetensors.h"
#include "registry.h"
#include "runner.h"
#include "testing/cli_testing.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using Result = test_support::CliResult;
using test_support::Cli;
using test_support::ReadFile;
using ::testing::AllOf;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::Not;

const std::string kProbeDir = NAVLAB_BINARY_DIR "/test_plugins/agents";

std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string item;
  std::istringstream in(s);
  while (std::getline(in, item, sep)) out.push_back(item);
  if (!s.empty() && s.back() == sep && sep != '\n') out.emplace_back();  // "a," is 2 fields
  return out;
}

// A CSV file (no quoted fields) as a header and rows of named fields.
struct Csv {
  std::vector<std::string> header;
  std::vector<std::map<std::string, std::string>> rows;
};

Csv ReadCsv(const fs::path& p) {
  Csv csv;
  const std::vector<std::string> lines = Split(ReadFile(p), '\n');
  if (lines.empty()) return csv;
  csv.header = Split(lines[0], ',');
  for (size_t i = 1; i < lines.size(); ++i) {
    const std::vector<std::string> fields = Split(lines[i], ',');
    EXPECT_EQ(fields.size(), csv.header.size()) << p << " line " << i + 1;
    std::map<std::string, std::string> row;
    for (size_t k = 0; k < fields.size() && k < csv.header.size(); ++k) {
      row[csv.header[k]] = fields[k];
    }
    csv.rows.push_back(std::move(row));
  }
  return csv;
}

class EvalTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        fs::temp_directory_path() /
        ("navlab_eval_" +
         std::string(
             ::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path Write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    std::ofstream(p) << text;
    return p;
  }

  // Runs a one-seed experiment with `agent` (and `extra` appended) and
  // returns its trial folder.
  fs::path Train(const std::string& agent, const std::string& extra = "",
                 std::vector<std::string> more_args = {}) {
    const fs::path f = Write("train.toml", R"([experiment]
name = "train"
seeds = [3]
episodes = 3
trajectory_every = 1

[env]
plugin = "circular_mwm"

[encoder]
plugin = "sightlines_raw"

[agent]
plugin = ")" + agent + "\"\n" + extra);
    std::vector<std::string> args = {
        "--plugin-path", kProbeDir, "run",
        f.string(),      "--out",   (dir_ / "train").string()};
    args.insert(args.end(), more_args.begin(), more_args.end());
    const Result r = Cli(args);
    EXPECT_EQ(r.code, 0) << r.err;
    return dir_ / "train" / "seed_3";
  }

  Result Eval(const fs::path& trial, std::vector<std::string> args = {}) {
    std::vector<std::string> all = {"--plugin-path", kProbeDir, "eval",
                                    trial.string()};
    all.insert(all.end(), args.begin(), args.end());
    return Cli(all);
  }

  fs::path dir_;
};

int SumSteps(const Csv& episodes) {
  int steps = 0;
  for (const auto& row : episodes.rows) steps += std::stoi(row.at("steps"));
  return steps;
}

// trace.csv: within each episode the steps count 0, 1, ..., n - 1, one row
// per decision, then row n holds the final pose (action -1, no q or obs
// values), n being its `steps` in episodes.csv.
void ExpectTraceMatchesEpisodes(const Csv& trace, const Csv& episodes) {
  ASSERT_EQ(static_cast<int>(trace.rows.size()),
            SumSteps(episodes) + static_cast<int>(episodes.rows.size()));
  size_t row = 0;
  for (const auto& e : episodes.rows) {
    const int steps = std::stoi(e.at("steps"));
    for (int t = 0; t <= steps; ++t, ++row) {
      ASSERT_EQ(trace.rows[row].at("episode"), e.at("episode"));
      ASSERT_EQ(trace.rows[row].at("step"), std::to_string(t));
      ASSERT_EQ(trace.rows[row].at("action") == "-1", t == steps) << row;
    }
    for (const auto& [name, value] : trace.rows[row - 1]) {
      if (name.rfind("q_", 0) == 0 || name.rfind("obs_", 0) == 0) {
        ASSERT_EQ(value, "") << name;
      }
    }
  }
}

// --- checkpoints
// -------------------------------------------------------------------

TEST_F(EvalTest, CheckpointsAreSavedAfterEveryKthEpisode) {
  const fs::path trial = Train("checkpoint_probe", "",
                               {"--set", "experiment.episodes=5", "--set",
                                "experiment.checkpoint_every=2"});
  // The probe saves how many episodes it has completed.
  EXPECT_EQ(ReadFile(trial / "checkpoints/episode_000002/state.txt"), "2");
  EXPECT_EQ(ReadFile(trial / "checkpoints/episode_000004/state.txt"), "4");
  EXPECT_EQ(ReadFile(trial / "state.txt"), "5") << "the final state, in the trial";
  std::vector<std::string> folders;
  for (const auto& e : fs::directory_iterator(trial / "checkpoints")) {
    folders.push_back(e.path().filename().string());
  }
  std::sort(folders.begin(), folders.end());
  EXPECT_THAT(folders, ElementsAre("episode_000002", "episode_000004"))
      << "no other folder, no temporary one left";
  EXPECT_THAT(ReadFile(trial / "resolved.toml"),
              HasSubstr("\ncheckpoint_every = 2\n"));
}

TEST_F(EvalTest, WithoutCheckpointEveryOnlyTheFinalStateIsSaved) {
  const fs::path trial = Train("checkpoint_probe");
  EXPECT_EQ(ReadFile(trial / "state.txt"), "3");
  EXPECT_FALSE(fs::exists(trial / "checkpoints"));
  EXPECT_THAT(ReadFile(trial / "resolved.toml"),
              HasSubstr("\ncheckpoint_every = 0\n"));
}

TEST_F(EvalTest, CheckpointEveryIsCheckedLikeTrajectoryEvery) {
  const fs::path f = Write("c.toml", R"([experiment]
name = "c"
checkpoint_every = -2
[env]
plugin = "circular_mwm"
[agent]
plugin = "random"
)");
  Result r = Cli({"validate", f.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("c.toml:3:"),
                           HasSubstr("experiment.checkpoint_every"),
                           HasSubstr("an integer >= 0")));
  r = Cli({"run", f.string(), "--set", "experiment.checkpoint_every=1.5",
           "--out", (dir_ / "out").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("--set experiment.checkpoint_every=1.5"),
                           HasSubstr("an integer")));
  EXPECT_FALSE(fs::exists(dir_ / "out"));
  r = Cli({"validate", f.string(), "--set", "experiment.checkpoint_every=4"});
  EXPECT_EQ(r.code, 0) << r.err;
}

// --- eval
// ----------------------------------------------------------------------------

TEST_F(EvalTest, EvalOfARandomAgentWritesEpisodesTraceAndConfig) {
  const fs::path trial = Train("random");
  const Result r = Eval(trial, {"--episodes", "4"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("eval: 4 episode(s), success rate"),
                           HasSubstr("mean steps"),
                           HasSubstr((trial / "eval").string())));
  const Csv episodes = ReadCsv(trial / "eval/episodes.csv");
  EXPECT_EQ(episodes.header, ReadCsv(trial / "episodes.csv").header)
      << "the columns of training's episodes.csv";
  ASSERT_EQ(episodes.rows.size(), 4u);
  EXPECT_EQ(episodes.rows[3].at("episode"), "3");

  const Csv trace = ReadCsv(trial / "eval/trace.csv");
  // No q columns: the random agent has no action values.
  std::vector<std::string> expected = {"episode", "step",   "x",     "y",
                                       "heading", "action", "reward"};
  for (int i = 0; i < 12; ++i) {
    expected.push_back("obs_d" + std::to_string(i));
    expected.push_back("obs_c" + std::to_string(i));
  }
  EXPECT_EQ(trace.header, expected);
  ExpectTraceMatchesEpisodes(trace, episodes);

  // eval.toml: valid TOML holding the eval settings and the trial's tables.
  const toml::table t = toml::parse_file((trial / "eval/eval.toml").string());
  EXPECT_EQ(t["eval"]["episodes"].value<int64_t>(), 4);
  EXPECT_EQ(t["eval"]["seed"].value<int64_t>(), 3) << "the trial seed";
  EXPECT_EQ(fs::path(*t["eval"]["checkpoint"].value<std::string>()),
            fs::absolute(trial).lexically_normal());
  EXPECT_EQ(t["agent"]["plugin"].value<std::string>(), "random");
  EXPECT_EQ(t["env"]["platform_radius"].value<double>(), 0.75);
  for (const auto& e : fs::recursive_directory_iterator(trial / "eval")) {
    EXPECT_NE(e.path().extension(), ".tmp") << e.path();
  }
}

TEST_F(EvalTest, TheOracleReachesThePlatformInEveryEvalEpisode) {
  const fs::path trial = Train("oracle");
  const Result r = Eval(trial, {"--episodes", "20"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("success rate 1.000 (20/20)"));
  const Csv episodes = ReadCsv(trial / "eval/episodes.csv");
  ASSERT_EQ(episodes.rows.size(), 20u);
  for (const auto& row : episodes.rows) EXPECT_EQ(row.at("success"), "1");
  ExpectTraceMatchesEpisodes(ReadCsv(trial / "eval/trace.csv"), episodes);
}

// trace.csv is written from RunEpisode's StepView: check its meaning against
// the trajectory of the same episode. Step t is taken in the pose of
// trajectory point t (the state before the step) and its action and reward
// are those of trajectory point t + 1.
TEST_F(EvalTest, AStepViewHoldsTheStateBeforeTheStep) {
  const Registry registry = Registry::LoadDefault();
  TrialConfig config;
  config.seed = 5;
  config.id = "view";
  config.env.plugin = "circular_mwm";
  config.agent.plugin = "oracle";
  const ResolvedTrial trial = ResolveTrial(registry, config);
  TrialObjects objects(registry, trial);
  std::vector<TrajectoryPoint> trajectory;
  std::vector<StepView> views;
  std::vector<StepInfo> before;
  std::vector<std::vector<float>> observations;
  const EpisodeStats stats =
      RunEpisode(objects, 0, 17, &trajectory, [&](const StepView& v) {
        views.push_back(v);
        before.push_back(*v.before);
        observations.emplace_back(v.observation.begin(), v.observation.end());
      });
  ASSERT_EQ(static_cast<int>(views.size()), stats.steps);
  ASSERT_EQ(trajectory.size(), views.size() + 1);
  for (size_t t = 0; t < views.size(); ++t) {
    EXPECT_EQ(views[t].step, static_cast<int>(t));
    EXPECT_EQ(before[t].x, trajectory[t].x);
    EXPECT_EQ(before[t].y, trajectory[t].y);
    EXPECT_EQ(before[t].heading, trajectory[t].heading);
    EXPECT_EQ(views[t].action, trajectory[t + 1].action);
    EXPECT_EQ(observations[t].size(), 24u);
    EXPECT_TRUE(views[t].action_values.empty()) << "the oracle has none";
  }
  EXPECT_TRUE(stats.success);
  EXPECT_FALSE(before.back().on_platform) << "the last row is before the step";
}

TEST_F(EvalTest, EvalStartsDifferFromTrainingButThePlatformIsTheSame) {
  const fs::path trial = Train("oracle");
  ASSERT_EQ(Eval(trial, {"--episodes", "3"}).code, 0);
  const Csv train = ReadCsv(trial / "trajectories.csv");
  const Csv eval = ReadCsv(trial / "eval/trace.csv");
  // Episode 0's start pose: step 0 of trajectories.csv, step 0 of trace.csv.
  EXPECT_NE(train.rows[0].at("x") + "," + train.rows[0].at("y"),
            eval.rows[0].at("x") + "," + eval.rows[0].at("y"));
  // The same trial: the same environment parameters and trial seed, which
  // draws the platform.
  const toml::table t = toml::parse_file((trial / "eval/eval.toml").string());
  const toml::table resolved =
      toml::parse_file((trial / "resolved.toml").string());
  EXPECT_EQ(*t["env"].as_table(), *resolved["env"].as_table());
  EXPECT_EQ(*t["experiment"]["seeds"].as_array(),
            *resolved["experiment"]["seeds"].as_array());
  // --seed moves the starts again.
  ASSERT_EQ(Eval(trial, {"--episodes", "3", "--seed", "11", "--output",
                         (dir_ / "other").string()})
                .code,
            0);
  EXPECT_NE(ReadFile(dir_ / "other/trace.csv"), ReadFile(trial / "eval/trace.csv"));
  EXPECT_THAT(ReadFile(dir_ / "other/eval.toml"), HasSubstr("\nseed = 11"));
}

TEST_F(EvalTest, EvalIsDeterministic) {
  const fs::path trial = Train("checkpoint_probe");
  ASSERT_EQ(
      Eval(trial, {"--episodes", "3", "--output", (dir_ / "a").string()}).code,
      0);
  ASSERT_EQ(
      Eval(trial, {"--episodes", "3", "--output", (dir_ / "b").string()}).code,
      0);
  for (const char* file : {"trace.csv", "episodes.csv", "eval.toml"}) {
    EXPECT_EQ(ReadFile(dir_ / "a" / file), ReadFile(dir_ / "b" / file)) << file;
    EXPECT_FALSE(ReadFile(dir_ / "a" / file).empty()) << file;
  }
}

TEST_F(EvalTest, EpisodesOptionSetsTheCount) {
  const fs::path trial = Train("random");
  ASSERT_EQ(Eval(trial, {"--episodes", "7"}).code, 0);
  EXPECT_EQ(ReadCsv(trial / "eval/episodes.csv").rows.size(), 7u);
  ASSERT_EQ(Eval(trial, {"--overwrite"}).code, 0);
  EXPECT_EQ(ReadCsv(trial / "eval/episodes.csv").rows.size(), 100u)
      << "the default";
  for (const char* bad : {"0", "-3", "x", "1000000001"}) {
    const Result r =
        Eval(trial, {"--episodes", bad, "--output", (dir_ / "bad").string()});
    EXPECT_EQ(r.code, 2) << bad;
    EXPECT_THAT(r.err, HasSubstr("--episodes")) << bad;
  }
  EXPECT_FALSE(fs::exists(dir_ / "bad"));
}

TEST_F(EvalTest, SetOverridesAreApplied) {
  const fs::path trial = Train("random");
  const Result r = Eval(trial, {"--episodes", "5", "--set", "env.max_steps=7"});
  ASSERT_EQ(r.code, 0) << r.err;
  const Csv episodes = ReadCsv(trial / "eval/episodes.csv");
  for (const auto& row : episodes.rows) {
    EXPECT_LE(std::stoi(row.at("steps")), 7);
  }
  EXPECT_EQ(episodes.rows[0].at("steps"), "7") << "a random walk times out";
  ExpectTraceMatchesEpisodes(ReadCsv(trial / "eval/trace.csv"), episodes);
  const std::string config = ReadFile(trial / "eval/eval.toml");
  EXPECT_THAT(config, AllOf(HasSubstr("\nmax_steps = 7\n"),
                            HasSubstr("overrides = [\"env.max_steps=7\"]")));
  EXPECT_THAT(ReadFile(trial / "resolved.toml"), Not(HasSubstr("max_steps = 7")));
}

TEST_F(EvalTest, EvalLoadsTheCheckpointAndWritesActionValues) {
  const fs::path trial = Train("checkpoint_probe", "",
                               {"--set", "experiment.episodes=4", "--set",
                                "experiment.checkpoint_every=2"});
  const fs::path checkpoint = trial / "checkpoints/episode_000002";
  Result r =
      Eval(trial, {"--episodes", "2", "--checkpoint", checkpoint.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  Csv episodes = ReadCsv(trial / "eval/episodes.csv");
  EXPECT_EQ(episodes.rows[0].at("loaded"), "2");
  EXPECT_EQ(episodes.rows[0].at("eval_mode"), "1");
  EXPECT_THAT(ReadFile(trial / "eval/eval.toml"),
              HasSubstr("checkpoint = \"" +
                        fs::absolute(checkpoint).lexically_normal().string()));
  const Csv trace = ReadCsv(trial / "eval/trace.csv");
  EXPECT_EQ(std::vector<std::string>(trace.header.begin() + 7,
                                     trace.header.begin() + 12),
            (std::vector<std::string>{"q_stay", "q_right", "q_left",
                                      "q_forward", "obs_d0"}));
  // The probe's values are obs_d0 + a / 3, written to full float precision.
  const float d0 = std::stof(trace.rows[0].at("obs_d0"));
  EXPECT_EQ(std::stof(trace.rows[0].at("q_left")), d0 + 2.0f / 3.0f);
  EXPECT_EQ(trace.rows[0].at("q_left"), fmt::format("{}", d0 + 2.0f / 3.0f));

  // The default checkpoint is the trial folder: the final state.
  r = Eval(trial, {"--episodes", "1", "--overwrite"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(ReadCsv(trial / "eval/episodes.csv").rows[0].at("loaded"), "4");
}

TEST_F(EvalTest, AnAgentWithoutValuesGetsNoQColumnsAndAChangingCountFails) {
  const fs::path trial =
      Train("checkpoint_probe", "action_values = \"none\"\n");
  ASSERT_EQ(Eval(trial, {"--episodes", "1"}).code, 0);
  const Csv trace = ReadCsv(trial / "eval/trace.csv");
  EXPECT_EQ(trace.header[7], "obs_d0");
  const std::string before = ReadFile(trial / "eval/trace.csv");

  const Result r = Eval(trial, {"--episodes", "1", "--overwrite", "--set",
                                "agent.action_values=change"});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, AllOf(HasSubstr("`checkpoint_probe`"),
                           HasSubstr("returned 1 action values"),
                           HasSubstr("but 4 at the first step")));
  // The failed eval changed nothing: the earlier results are whole, and its
  // own (a half trace) are gone with their temporary folder.
  EXPECT_EQ(ReadFile(trial / "eval/trace.csv"), before);
  for (const auto& e : fs::directory_iterator(trial)) {
    EXPECT_EQ(e.path().filename().string().rfind(".eval.", 0), std::string::npos)
        << e.path();
  }
}

TEST_F(EvalTest, RepeatedObservationNamesAreMadeUnique) {
  const fs::path f = Write("chain.toml", R"([experiment]
name = "chain"
seeds = [0]
episodes = 1
[env]
plugin = "circular_mwm"
[[encoder]]
plugin = "previous_action"
[[encoder]]
plugin = "previous_action"
[agent]
plugin = "random"
)");
  ASSERT_EQ(Cli({"run", f.string(), "--out", (dir_ / "chain").string()}).code,
            0);
  ASSERT_EQ(Eval(dir_ / "chain/seed_0", {"--episodes", "1"}).code, 0);
  const Csv trace = ReadCsv(dir_ / "chain/seed_0/eval/trace.csv");
  EXPECT_THAT(trace.header,
              AllOf(::testing::Contains("obs_prev_action=stay"),
                    ::testing::Contains("obs_prev_action=stay_2"),
                    ::testing::Contains("obs_prev_action=forward_2")));
  EXPECT_EQ(
      std::set<std::string>(trace.header.begin(), trace.header.end()).size(),
      trace.header.size());
}

TEST_F(EvalTest, UniqueNamesSkipsNamesAlreadyTaken) {
  EXPECT_THAT(UniqueNames({"a", "b", "a", "a_2", "a", "b"}),
              ElementsAre("a", "b", "a_3", "a_2", "a_4", "b_2"));
}

TEST_F(EvalTest, BadInputExitsTwoNamingTheFileOrKey) {
  Result r = Eval(dir_ / "nope");
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr((dir_ / "nope").string()),
                           HasSubstr("does not exist")));

  fs::create_directories(dir_ / "empty");
  r = Eval(dir_ / "empty");
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr((dir_ / "empty/resolved.toml").string()),
                           HasSubstr("not a trial folder")));

  const fs::path trial = Train("random");
  r = Eval(dir_ / "train");  // the experiment's folder, not a trial's
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("trials.csv lists them"));

  r = Eval(trial, {"--set", "env.platform_radiu=1"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("--set env.platform_radiu=1"),
                           HasSubstr("did you mean `platform_radius`?")));
  r = Eval(trial, {"--set", "experiment.episodez=1"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("did you mean `episodes`?"));
  r = Eval(trial, {"--set", "experiment.seeds=[1,2]"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("evaluates one"));
  r = Eval(trial, {"--checkpoint", (dir_ / "nowhere").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("checkpoint folder"));
  r = Eval(trial, {"--bogus"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("navlab eval --help"));
  EXPECT_EQ(Cli({"eval"}).code, 2);

  // An error in resolved.toml itself names its line.
  std::string text = ReadFile(trial / "resolved.toml");
  text.replace(text.find("platform_radius = 0.75"), 22,
               "platform_radius = -1.0");
  std::ofstream(trial / "resolved.toml") << text;
  r = Eval(trial);
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr((trial / "resolved.toml").string() + ":"),
                           HasSubstr("platform_radius")));
  EXPECT_FALSE(fs::exists(trial / "eval")) << "a refused eval wrote files";
}

// Every way a model file can be wrong, through `navlab eval --checkpoint`:
// exit code 2, the file and the reason, and nothing written.
TEST_F(EvalTest, ABadModelFileExitsTwoNamingTheFileAndWhy) {
  const fs::path trial =
      Train("dtqn", "preset = \"tiny\"\n", {"--set", "env.max_steps=20"});
  const fs::path model = trial / "model.safetensors";
  ASSERT_TRUE(fs::exists(model));
  const safetensors::File saved = safetensors::File::Read(model);
  ASSERT_EQ(saved.metadata().at("navlab.obs_dim"), "24");
  struct Tensor {
    std::string name;
    std::vector<int64_t> shape;
    std::vector<float> values;
  };
  std::vector<Tensor> tensors;
  for (const std::string& name : saved.Names()) {
    tensors.push_back({name,
                       {saved.Shape(name).begin(), saved.Shape(name).end()},
                       {saved.Data(name).begin(), saved.Data(name).end()}});
  }
  ASSERT_GE(tensors.size(), 3u);
  const std::string bytes = ReadFile(model);

  // label -> (checkpoint folder, what the message says)
  std::map<std::string, std::pair<fs::path, std::vector<std::string>>> cases;
  auto folder = [&](const std::string& label) {
    const fs::path d = dir_ / "bad" / label;
    fs::create_directories(d);
    return d;
  };
  auto write = [&](const std::string& label, const std::vector<Tensor>& ts,
                   const std::map<std::string, std::string>& metadata,
                   std::vector<std::string> expected) {
    std::vector<safetensors::TensorView> views;
    for (const Tensor& t : ts) views.push_back({t.name, t.shape, t.values});
    const fs::path d = folder(label);
    safetensors::Write(d / "model.safetensors", views, metadata);
    cases[label] = {d, std::move(expected)};
  };
  auto raw = [&](const std::string& label, const std::string& content,
                 std::vector<std::string> expected) {
    const fs::path d = folder(label);
    std::ofstream(d / "model.safetensors", std::ios::binary) << content;
    cases[label] = {d, std::move(expected)};
  };

  std::vector<Tensor> nan = tensors;
  nan[1].values[3] = std::numeric_limits<float>::quiet_NaN();
  write("nan", nan, saved.metadata(),
        {"tensor \"" + nan[1].name + "\" holds nan at index 3", "not finite"});
  std::vector<Tensor> inf = tensors;
  inf[0].values[0] = -std::numeric_limits<float>::infinity();
  write("inf", inf, saved.metadata(),
        {"tensor \"" + inf[0].name + "\" holds -inf at index 0"});
  std::vector<Tensor> extra = tensors;
  extra.push_back({"extra.weight", {2}, {0.0f, 1.0f}});
  write("extra", extra, saved.metadata(),
        {"1 unexpected tensor(s): \"extra.weight\"", "hint:"});
  std::vector<Tensor> missing = tensors;
  missing.erase(missing.begin() + 1);
  missing.pop_back();
  write("missing", missing, saved.metadata(),
        {"2 missing tensor(s): \"" + tensors[1].name + "\", \"" +
         tensors.back().name + "\""});
  std::map<std::string, std::string> metadata = saved.metadata();
  metadata["navlab.obs_dim"] = "999";
  write("obs_dim", tensors, metadata,
        {"metadata \"navlab.obs_dim\" (the observation size) is \"999\", but "
         "the loader's is \"24\""});
  metadata = saved.metadata();
  metadata["navlab.plugin"] = "drqn";
  write("plugin", tensors, metadata,
        {"\"navlab.plugin\"", "is \"drqn\", but the loader's is \"dtqn\""});
  metadata = saved.metadata();
  metadata["navlab.num_actions"] = "5";
  write("num_actions", tensors, metadata, {"\"navlab.num_actions\"", "\"4\""});
  std::string flipped = bytes;
  flipped[flipped.size() - 2] =
      static_cast<char>(flipped[flipped.size() - 2] ^ 0x10);
  raw("checksum", flipped, {"does not match its checksum", "damaged"});
  raw("truncated", bytes.substr(0, bytes.size() - 4), {"truncated"});
  raw("empty", "", {"not a safetensors file"});
  const fs::path fifo = folder("fifo");
  ASSERT_EQ(::mkfifo((fifo / "model.safetensors").c_str(), 0600), 0);
  cases["fifo"] = {fifo, {"a FIFO (named pipe), not a regular file"}};
  const fs::path dir = folder("folder");
  fs::create_directories(dir / "model.safetensors");
  cases["folder"] = {dir, {"a folder, not a regular file"}};

  for (const auto& [label, c] : cases) {
    SCOPED_TRACE(label);
    const auto& [checkpoint, expected] = c;
    const fs::path out = dir_ / "evals" / label;
    const Result r =
        Eval(trial, {"--episodes", "1", "--checkpoint", checkpoint.string(),
                     "--output", out.string()});
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_THAT(r.err,
                HasSubstr((checkpoint / "model.safetensors").string() + ": "));
    for (const std::string& e : expected) EXPECT_THAT(r.err, HasSubstr(e));
    EXPECT_FALSE(fs::exists(out)) << "a refused eval wrote files";
  }

  // the good file, and one without a checksum (older navlab, other
  // writers), are accepted
  const Result good = Eval(trial, {"--episodes", "1"});
  EXPECT_EQ(good.code, 0) << good.err;
  std::string unchecked = bytes;
  const size_t at = unchecked.find("\"navlab.checksum\":\"crc32:");
  ASSERT_NE(at, std::string::npos);
  const size_t end = unchecked.find(',', at) + 1;  // the key after it stays
  unchecked.replace(at, end - at, std::string(end - at, ' '));
  raw("unchecked", unchecked, {});
  const Result old = Eval(trial, {"--episodes", "1", "--checkpoint",
                                  cases["unchecked"].first.string(), "--output",
                                  (dir_ / "evals/unchecked").string()});
  EXPECT_EQ(old.code, 0) << old.err;
}

TEST_F(EvalTest, AnExistingOutputIsRefusedUnlessOverwrite) {
  const fs::path trial = Train("random");
  ASSERT_EQ(Eval(trial, {"--episodes", "2"}).code, 0);
  Result r = Eval(trial, {"--episodes", "3"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--overwrite"));
  EXPECT_EQ(ReadCsv(trial / "eval/episodes.csv").rows.size(), 2u);
  r = Eval(trial, {"--episodes", "3", "--overwrite"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(ReadCsv(trial / "eval/episodes.csv").rows.size(), 3u);

  // --overwrite replaces only an eval folder: never the trial, nor a
  // folder of other files.
  r = Eval(trial, {"--output", trial.string(), "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_TRUE(fs::exists(trial / "episodes.csv"));
  fs::create_directories(dir_ / "notes");
  std::ofstream(dir_ / "notes/thesis.txt") << "precious";
  r = Eval(trial, {"--output", (dir_ / "notes").string(), "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("not made by navlab eval (no eval.toml)"));
  EXPECT_EQ(ReadFile(dir_ / "notes/thesis.txt"), "precious");
  // An eval folder that holds the trial is kept too.
  std::ofstream(dir_ / "train/eval.toml") << "";
  r = Eval(trial, {"--output", (dir_ / "train").string(), "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("it contains"));
  EXPECT_TRUE(fs::exists(trial / "resolved.toml"));
}

TEST_F(EvalTest, OverwriteReplacesOnlyWhatEvalWrote) {
  const fs::path trial = Train("random");
  ASSERT_EQ(Eval(trial, {"--episodes", "2"}).code, 0);
  const std::string episodes = ReadFile(trial / "eval/episodes.csv");
  // a file of the user's in the eval folder: nothing is replaced
  std::ofstream(trial / "eval/notes.txt") << "mine";
  Result r = Eval(trial, {"--episodes", "3", "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("notes.txt"),
                           HasSubstr("navlab did not write")));
  EXPECT_EQ(ReadFile(trial / "eval/notes.txt"), "mine");
  EXPECT_EQ(ReadFile(trial / "eval/episodes.csv"), episodes);
  fs::remove(trial / "eval/notes.txt");

  r = Eval(trial, {"--episodes", "3", "--overwrite"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(ReadCsv(trial / "eval/episodes.csv").rows.size(), 3u);
  EXPECT_THAT(r.out, HasSubstr("results in " + (trial / "eval").string()));

  // The working folder is never the output folder, even when empty: the
  // new folder is made beside the output folder.
  const fs::path empty = dir_ / "empty";
  fs::create_directories(empty);
  const fs::path cwd = fs::current_path();
  fs::current_path(empty);
  const Result dot = Eval(trial, {"--episodes", "1", "--out", "."});
  const Result named = Eval(trial, {"--episodes", "1", "--out", empty.string()});
  fs::current_path(cwd);
  for (const Result& e : {dot, named}) {
    EXPECT_EQ(e.code, 2);
    EXPECT_THAT(e.err, HasSubstr("is the working folder or contains it"));
  }
  EXPECT_TRUE(fs::is_empty(empty));
  for (const auto& e : fs::directory_iterator(dir_)) {
    EXPECT_EQ(e.path().filename().string().rfind(".empty.", 0), std::string::npos)
        << e.path();
  }
}

// --- eval --attention / --hidden
// ----------------------------------------------------------

// attention.csv's rows, by (episode, step), then (layer, head): the
// (key_step, lag, weight) of each key in file order.
struct Key {
  int key_step, lag;
  double weight;
};
using StepHeads = std::map<std::pair<int, int>, std::vector<Key>>;
std::map<std::pair<int, int>, StepHeads> ReadAttention(const fs::path& p) {
  const Csv csv = ReadCsv(p);
  EXPECT_EQ(csv.header,
            (std::vector<std::string>{"episode", "step", "layer", "head",
                                      "key_step", "lag", "weight"}));
  std::map<std::pair<int, int>, StepHeads> out;
  std::pair<int, int> previous_step{-1, -1}, previous_head{-1, -1};
  for (const auto& row : csv.rows) {
    const std::pair<int, int> step{std::stoi(row.at("episode")),
                                   std::stoi(row.at("step"))};
    const std::pair<int, int> head{std::stoi(row.at("layer")),
                                   std::stoi(row.at("head"))};
    // ordered by episode, step, layer, head
    EXPECT_TRUE(step > previous_step ||
                (step == previous_step && head >= previous_head))
        << row.at("episode") << " " << row.at("step");
    previous_step = step;
    previous_head = head;
    out[step][head].push_back({std::stoi(row.at("key_step")),
                               std::stoi(row.at("lag")),
                               std::stod(row.at("weight"))});
  }
  return out;
}

// Every decision (step < steps of its episode) has layers x heads rows of
// weights summing to 1 over `keys(episode, step)` keys, oldest first: lags
// n-1 .. 0, key_step = step - lag.
void ExpectAttentionRows(
    const std::map<std::pair<int, int>, StepHeads>& attention,
    const Csv& episodes, int layers, int heads,
    const std::function<int(int, int)>& keys) {
  size_t decisions = 0;
  for (const auto& e : episodes.rows) {
    const int episode = std::stoi(e.at("episode"));
    for (int t = 0; t < std::stoi(e.at("steps")); ++t, ++decisions) {
      SCOPED_TRACE(fmt::format("episode {} step {}", episode, t));
      const auto it = attention.find({episode, t});
      ASSERT_NE(it, attention.end());
      ASSERT_EQ(it->second.size(), static_cast<size_t>(layers * heads));
      for (const auto& [lh, ks] : it->second) {
        EXPECT_LT(lh.first, layers);
        EXPECT_LT(lh.second, heads);
        const int n = keys(episode, t);
        ASSERT_EQ(ks.size(), static_cast<size_t>(n));
        double sum = 0.0;
        for (int j = 0; j < n; ++j) {
          EXPECT_EQ(ks[j].lag, n - 1 - j);
          EXPECT_EQ(ks[j].key_step, t - ks[j].lag);
          EXPECT_GE(ks[j].weight, 0.0);
          sum += ks[j].weight;
        }
        EXPECT_NEAR(sum, 1.0, 1e-5);
      }
    }
  }
  EXPECT_EQ(attention.size(), decisions) << "no row for a final pose";
}

// A transformer of the quickstart's shape (2 layers, 4 heads, d 32) with a
// short context, so that episodes outgrow it; dropout stays on in eval
// (eval_dropout follows dropout_acting), so the masks' draws are in play.
const std::string kSmallDtqn =
    "preset = \"tiny\"\nlayers = 2\nheads = 4\nd_model = 32\nffn = 64\n"
    "context_length = 5\n";

TEST_F(EvalTest, AttentionCsvHoldsTheActingQuerysWeightsAndChangesNothing) {
  const fs::path trial =
      Train("dtqn", kSmallDtqn, {"--set", "env.max_steps=20"});
  ASSERT_EQ(Eval(trial, {"--episodes", "3"}).code, 0);
  const fs::path with = dir_ / "with_attention";
  const Result r = Eval(
      trial, {"--episodes", "3", "--attention", "--output", with.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_FALSE(fs::exists(trial / "eval/attention.csv"));
  EXPECT_FALSE(fs::exists(with / "hidden.csv"));
  // recording changes no result
  EXPECT_EQ(ReadFile(with / "episodes.csv"), ReadFile(trial / "eval/episodes.csv"));
  EXPECT_EQ(ReadFile(with / "trace.csv"), ReadFile(trial / "eval/trace.csv"));
  const Csv episodes = ReadCsv(with / "episodes.csv");
  EXPECT_GT(std::stoi(episodes.rows[0].at("steps")), 5)
      << "an episode longer than the context";
  // the context is cleared at episode starts (tiny:
  // clear_context_on_reset): min(t + 1, context_length) keys at step t
  ExpectAttentionRows(ReadAttention(with / "attention.csv"), episodes, 2, 4,
                      [](int, int t) { return std::min(t + 1, 5); });
  const toml::table t = toml::parse_file((with / "eval.toml").string());
  EXPECT_EQ(t["eval"]["attention"].value<bool>(), true);
  EXPECT_EQ(t["eval"]["hidden"].value<bool>(), false);

  // dtqn has no recurrent state
  const Result h = Eval(trial, {"--hidden", "--output", (dir_ / "h").string()});
  EXPECT_EQ(h.code, 2);
  EXPECT_THAT(h.err, AllOf(HasSubstr("--hidden: agent `dtqn` records no"),
                           HasSubstr("agents that do:"), HasSubstr("drqn"),
                           HasSubstr("`dtqn` supports --attention")));
  EXPECT_FALSE(fs::exists(dir_ / "h")) << "a refused eval wrote files";
}

// With the context kept across episodes (the paper code's rule), the acting
// window runs on over eval episode starts: keys from before the episode
// have negative key_step. (Eval's first episode starts from the empty
// window of the freshly built agent.)
TEST_F(EvalTest, AttentionKeysCrossEpisodeStartsWhenTheContextIsKept) {
  const fs::path trial =
      Train("dtqn", kSmallDtqn + "clear_context_on_reset = false\n",
            {"--set", "env.max_steps=4"});
  ASSERT_EQ(Eval(trial, {"--episodes", "3", "--attention"}).code, 0);
  const Csv episodes = ReadCsv(trial / "eval/episodes.csv");
  std::map<int, int> before;  // decisions before each episode
  int total = 0;
  for (const auto& e : episodes.rows) {
    before[std::stoi(e.at("episode"))] = total;
    total += std::stoi(e.at("steps"));
  }
  const auto attention = ReadAttention(trial / "eval/attention.csv");
  ExpectAttentionRows(attention, episodes, 2, 4, [&](int e, int t) {
    return std::min(before[e] + t + 1, 5);
  });
  ASSERT_GT(before[1], 0);
  EXPECT_LT(attention.at({1, 0}).at({0, 0}).front().key_step, 0);
}

// hidden.csv holds the GRU state the Q-values came from: trace.csv's q
// columns are the Q head of the saved model applied to it, for acting over
// the window (the default) and with the state carried.
TEST_F(EvalTest, HiddenCsvHoldsTheStateTheQValuesCameFrom) {
  const fs::path trial =
      Train("drqn", "preset = \"tiny\"\n", {"--set", "env.max_steps=20"});
  ASSERT_EQ(Eval(trial, {"--episodes", "3"}).code, 0);
  const safetensors::File model =
      safetensors::File::Read(trial / "model.safetensors");
  const std::span<const int64_t> shape = model.Shape("head.weight");
  ASSERT_EQ(std::vector<int64_t>(shape.begin(), shape.end()),
            (std::vector<int64_t>{4, 16}));
  const std::span<const float> w = model.Data("head.weight");
  const std::span<const float> b = model.Data("head.bias");
  for (const std::string acting : {"window", "carried"}) {
    SCOPED_TRACE(acting);
    const fs::path out = dir_ / ("hidden_" + acting);
    const Result r =
        Eval(trial, {"--episodes", "3", "--hidden", "--set",
                     "agent.acting=" + acting, "--output", out.string()});
    ASSERT_EQ(r.code, 0) << r.err;
    if (acting == "window") {
      EXPECT_EQ(ReadFile(out / "episodes.csv"), ReadFile(trial / "eval/episodes.csv"));
      EXPECT_EQ(ReadFile(out / "trace.csv"), ReadFile(trial / "eval/trace.csv"));
    }
    EXPECT_FALSE(fs::exists(out / "attention.csv"));
    const Csv hidden = ReadCsv(out / "hidden.csv");
    std::vector<std::string> header = {"episode", "step"};
    for (int k = 0; k < 16; ++k) header.push_back("h" + std::to_string(k));
    EXPECT_EQ(hidden.header, header);
    const Csv episodes = ReadCsv(out / "episodes.csv");
    ASSERT_EQ(static_cast<int>(hidden.rows.size()), SumSteps(episodes));
    const Csv trace = ReadCsv(out / "trace.csv");
    const char* q_names[] = {"q_stay", "q_right", "q_left", "q_forward"};
    size_t row = 0;
    for (const auto& decision : trace.rows) {
      if (decision.at("action") == "-1") continue;  // a final pose
      const auto& h = hidden.rows.at(row++);
      ASSERT_EQ(h.at("episode"), decision.at("episode"));
      ASSERT_EQ(h.at("step"), decision.at("step"));
      for (int a = 0; a < 4; ++a) {
        double q = b[static_cast<size_t>(a)];
        for (int k = 0; k < 16; ++k) {
          const double hk = std::stod(h.at("h" + std::to_string(k)));
          EXPECT_LT(std::abs(hk), 1.0) << "a GRU state is within (-1, 1)";
          q += w[static_cast<size_t>(a * 16 + k)] * hk;
        }
        EXPECT_NEAR(q, std::stod(decision.at(q_names[a])), 1e-5)
            << "row " << row;
      }
    }
    EXPECT_EQ(row, hidden.rows.size());
  }

  // drqn has no attention
  const Result a =
      Eval(trial, {"--attention", "--output", (dir_ / "a").string()});
  EXPECT_EQ(a.code, 2);
  EXPECT_THAT(a.err, AllOf(HasSubstr("--attention: agent `drqn` records no "
                                     "attention weights"),
                           HasSubstr("agents that do:"), HasSubstr("dtqn"),
                           HasSubstr("`drqn` supports --hidden")));
  EXPECT_FALSE(fs::exists(dir_ / "a"));
}

// Both flags at once, through the test agent's made-up reports (see
// checkpoint_probe.cc): exact rows, sorted by layer although it reports
// layer 1 first.
TEST_F(EvalTest, BothFlagsWriteWhatTheAgentReports) {
  const fs::path trial = Train("checkpoint_probe");
  const Result r = Eval(trial, {"--episodes", "2", "--attention", "--hidden",
                                "--set", "env.max_steps=6"});
  ASSERT_EQ(r.code, 0) << r.err;
  const Csv episodes = ReadCsv(trial / "eval/episodes.csv");
  const Csv trace = ReadCsv(trial / "eval/trace.csv");
  std::string attention = "episode,step,layer,head,key_step,lag,weight\n";
  std::string hidden = "episode,step,h0,h1\n";
  for (const auto& row : trace.rows) {
    if (row.at("action") == "-1") continue;
    const int t = std::stoi(row.at("step"));
    const int n = std::min(t + 1, 3);
    for (int layer = 0; layer < 2; ++layer) {
      for (int lag = n - 1; lag >= 0; --lag) {
        attention +=
            fmt::format("{},{},{},0,{},{},{}\n", row.at("episode"), t, layer,
                        t - lag, lag, 1.0f / static_cast<float>(n));
      }
    }
    hidden +=
        fmt::format("{},{},{},{}\n", row.at("episode"), t, t, row.at("obs_d0"));
  }
  EXPECT_EQ(ReadFile(trial / "eval/attention.csv"), attention);
  EXPECT_EQ(ReadFile(trial / "eval/hidden.csv"), hidden);
}

TEST_F(EvalTest, AttentionOrHiddenForAnAgentWithoutThemExitsTwo) {
  const fs::path trial = Train("random");
  for (const std::string flag : {"--attention", "--hidden"}) {
    const Result r = Eval(trial, {flag});
    EXPECT_EQ(r.code, 2);
    EXPECT_THAT(r.err,
                AllOf(HasSubstr(flag + ": agent `random` records no"),
                      HasSubstr(flag == "--attention" ? "dtqn" : "drqn"),
                      HasSubstr("`random` records nothing for navlab eval")));
  }
  EXPECT_FALSE(fs::exists(trial / "eval")) << "a refused eval wrote files";
}

// An agent that declares internals but does not report them stops the eval
// (a plugin error, exit code 1) and leaves no partial attention.csv.
TEST_F(EvalTest, AnAgentThatReportsNoneOfWhatItDeclaresFails) {
  const fs::path trial = Train("checkpoint_probe", "internals = \"silent\"\n");
  Result r = Eval(trial, {"--attention"});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, AllOf(HasSubstr("agent `checkpoint_probe` at eval "
                                     "episode 0 step 0 reported no attention"),
                           HasSubstr("records.attention")));
  r = Eval(trial, {"--hidden", "--overwrite"});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr("reported its hidden state 0 times"));
  // neither failed eval left a file: no eval folder, no temporary one
  EXPECT_FALSE(fs::exists(trial / "eval"));
  for (const auto& e : fs::directory_iterator(trial)) {
    EXPECT_EQ(e.path().filename().string().rfind(".eval.", 0), std::string::npos)
        << e.path();
  }
}

TEST_F(EvalTest, HelpIsShown) {
  Result r = Cli({"eval", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_THAT(r.out,
              AllOf(HasSubstr("usage: navlab eval TRIAL_DIR"),
                    HasSubstr("--checkpoint DIR"), HasSubstr("trace.csv"),
                    HasSubstr("--attention"), HasSubstr("--hidden"),
                    HasSubstr("episode,step,layer,head,key_step,lag,weight"),
                    HasSubstr("--episodes 5")));
  r = Cli({"--help"});
  EXPECT_THAT(r.out, HasSubstr("eval TRIAL_DIR"));
}

}  // namespace
}  // namespace navlab
