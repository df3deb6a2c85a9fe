// Tests of experiment files: framework/src/config.h.
#include "config.h"

#include <gtest/gtest.h>
#include <toml++/toml.h>
#include <unistd.h>

#include <fstream>
#include <functional>
#include <string>

namespace navlab {
namespace {

namespace fs = std::filesystem;

class ConfigTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("navlab_config_test_" + std::to_string(getpid())) / info->name();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_.parent_path()); }

  // Writes `text` to `name` (relative to the test's folder) and returns the
  // path.
  fs::path Write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    fs::create_directories(p.parent_path());
    std::ofstream(p) << text;
    return p;
  }

  Experiment Load(const std::string& text,
                  const std::vector<std::string>& sets = {}) {
    return LoadExperiment(Write("exp.toml", text), sets);
  }

  std::string ExpPath() const { return (dir_ / "exp.toml").string(); }

  fs::path dir_;
};

// The ConfigError `f` throws; a test failure if it throws nothing or
// something else.
ConfigError Catch(const std::function<void()>& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not a ConfigError: " << e.what();
    return ConfigError({}, "", "<wrong exception>");
  }
  ADD_FAILURE() << "no error thrown";
  return ConfigError({}, "", "<no error>");
}

#define EXPECT_CONTAINS(haystack, needle)                          \
  EXPECT_NE(std::string(haystack).find(needle), std::string::npos) \
      << "`" << (haystack) << "` does not contain `" << (needle) << "`"

const char* kMinimal = R"(
[experiment]
name = "minimal"

[env]
plugin = "circular_mwm"

[agent]
plugin = "random"
)";

// --- [experiment]
// ------------------------------------------------------------------

TEST_F(ConfigTest, ExperimentDefaults) {
  const Experiment e = Load(kMinimal);
  EXPECT_EQ(e.file, dir_ / "exp.toml");
  EXPECT_EQ(e.settings.name, "minimal");
  EXPECT_EQ(e.settings.description, "");
  EXPECT_EQ(e.settings.seeds, std::vector<uint64_t>{0});
  EXPECT_EQ(e.settings.episodes, 100);
  EXPECT_EQ(e.settings.output, "");
  EXPECT_EQ(e.settings.trajectory_every, 0);
  EXPECT_EQ(e.settings.checkpoint_every, 0);
  EXPECT_TRUE(e.variants.empty());
  ASSERT_EQ(e.trials.size(), 1u);
  const TrialConfig& t = e.trials[0];
  EXPECT_EQ(t.id, "seed_0");
  EXPECT_EQ(t.variant, "");
  EXPECT_TRUE(t.sweep_point.empty());
  EXPECT_EQ(t.seed, 0u);
  EXPECT_EQ(t.env.plugin, "circular_mwm");
  EXPECT_EQ(t.agent.plugin, "random");
  EXPECT_TRUE(t.encoders.empty());
  EXPECT_TRUE(t.env.params.empty());
  EXPECT_EQ(t.experiment.episodes, 100);
}

TEST_F(ConfigTest, ExperimentValuesAndSeedOrder) {
  const Experiment e = Load(R"(
[experiment]
name = "random-baseline"
description = "A random walk."
seeds = [4, 0, 2]
episodes = 7
output = "runs/x"
trajectory_every = 3
checkpoint_every = 5
[env]
plugin = "circular_mwm"
[agent]
plugin = "random"
)");
  EXPECT_EQ(e.settings.name, "random-baseline");
  EXPECT_EQ(e.settings.description, "A random walk.");
  EXPECT_EQ(e.settings.seeds, (std::vector<uint64_t>{4, 0, 2}));
  EXPECT_EQ(e.settings.episodes, 7);
  EXPECT_EQ(e.settings.output, "runs/x");
  EXPECT_EQ(e.settings.trajectory_every, 3);
  ASSERT_EQ(e.trials.size(), 3u);
  EXPECT_EQ(e.trials[0].id, "seed_4");
  EXPECT_EQ(e.trials[1].id, "seed_0");
  EXPECT_EQ(e.trials[2].id, "seed_2");
  EXPECT_EQ(e.trials[2].seed, 2u);
  EXPECT_EQ(e.trials[1].experiment.episodes, 7);
  EXPECT_EQ(e.trials[1].experiment.trajectory_every, 3);
  EXPECT_EQ(e.trials[1].experiment.checkpoint_every, 5);
}

TEST_F(ConfigTest, UnknownExperimentKeySuggests) {
  const ConfigError e = Catch([&] {
    Load(
        "[experiment]\nname = \"x\"\nepisode = 3\n[env]\nplugin = \"a\"\n"
        "[agent]\nplugin = \"b\"\n");
  });
  EXPECT_EQ(e.where().file, ExpPath());
  EXPECT_EQ(e.where().line, 3);
  EXPECT_EQ(e.where().column, 1);
  EXPECT_EQ(e.key(), "experiment.episode");
  EXPECT_EQ(e.hint(), "did you mean `episodes`?");
  EXPECT_CONTAINS(e.what(), ExpPath() + ":3:1: error: ");
  EXPECT_CONTAINS(e.what(), "\n  hint: did you mean `episodes`?");
}

struct BadExperiment {
  std::string lines;  // inserted after `name = "x"` (line 3)
  int line;
  int column;
  std::string key;
  std::string message_part;
  std::string hint_part;
};

TEST_F(ConfigTest, ExperimentTypeErrors) {
  const std::vector<BadExperiment> cases = {
      {"seeds = \"0\"", 3, 9, "experiment.seeds", "must be a non-empty array",
       "seeds = [0, 1, 2, 3, 4]"},
      {"seeds = []", 3, 9, "experiment.seeds", "is empty", "seeds = ["},
      {"seeds = [1, -1]", 3, 13, "experiment.seeds", "negative", "seeds = ["},
      {"seeds = [1, 2.5]", 3, 13, "experiment.seeds", "must hold integers",
       "integers >= 0"},
      {"seeds = [1, 2, 1]", 3, 16, "experiment.seeds", "listed twice", "once"},
      {"episodes = 0", 3, 12, "experiment.episodes", "an integer >= 1",
       "episodes = 100"},
      {"episodes = 1.5", 3, 12, "experiment.episodes", "got the float 1.5",
       "episodes = 100"},
      {"episodes = \"10\"", 3, 12, "experiment.episodes", "got the string",
       "an integer >= 1"},
      {"trajectory_every = -1", 3, 20, "experiment.trajectory_every",
       "an integer >= 0", "0 writes no trajectories"},
      {"checkpoint_every = -1", 3, 20, "experiment.checkpoint_every",
       "an integer >= 0", "0 saves the agent only at the end"},
      {"checkpoint_every = 2.0", 3, 20, "experiment.checkpoint_every",
       "got the float 2.0", "checkpoint_every = 10"},
      {"output = 3", 3, 10, "experiment.output", "must be a string",
       "output = \"runs/baseline\""},
      {"description = true", 3, 15, "experiment.description",
       "must be a string", "a string"},
      {"descripton = \"a\"", 3, 1, "experiment.descripton", "unknown key",
       "did you mean `description`?"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.lines);
    const ConfigError e = Catch([&] {
      Load("[experiment]\nname = \"x\"\n" + c.lines +
           "\n[env]\nplugin = \"a\"\n[agent]\nplugin = \"b\"\n");
    });
    EXPECT_EQ(e.where().file, ExpPath());
    EXPECT_EQ(e.where().line, c.line);
    EXPECT_EQ(e.where().column, c.column);
    EXPECT_EQ(e.key(), c.key);
    EXPECT_CONTAINS(e.message(), c.message_part);
    EXPECT_CONTAINS(e.hint(), c.hint_part);
  }
}

TEST_F(ConfigTest, ExperimentNameErrors) {
  const std::string components =
      "[env]\nplugin = \"a\"\n[agent]\nplugin = \"b\"\n";
  ConfigError e = Catch([&] { Load(components); });
  EXPECT_EQ(e.where().file, ExpPath());
  EXPECT_EQ(e.where().line, 0);
  EXPECT_EQ(e.key(), "experiment");
  EXPECT_CONTAINS(e.message(), "missing [experiment]");
  EXPECT_CONTAINS(e.hint(), "name = ");

  e = Catch([&] { Load("[experiment]\nepisodes = 3\n" + components); });
  EXPECT_EQ(e.where().line, 1);
  EXPECT_EQ(e.key(), "experiment.name");
  EXPECT_CONTAINS(e.hint(), "name = \"random-baseline\"");

  e = Catch([&] { Load("[experiment]\nname = \"a b\"\n" + components); });
  EXPECT_EQ(e.where().line, 2);
  EXPECT_EQ(e.where().column, 8);
  EXPECT_EQ(e.key(), "experiment.name");
  EXPECT_CONTAINS(e.message(), "not a valid folder name");

  e = Catch([&] { Load("[experiment]\nname = 3\n" + components); });
  EXPECT_CONTAINS(e.message(), "must be a string");

  e = Catch([&] { Load("experiment = 3\n" + components); });
  EXPECT_EQ(e.key(), "experiment");
  EXPECT_CONTAINS(e.message(), "must be a table");
}

// --- sections and plugin tables
// -------------------------------------------------------

TEST_F(ConfigTest, UnknownSectionSuggests) {
  const ConfigError e =
      Catch([&] { Load(std::string(kMinimal) + "[agnet]\nlr = 1\n"); });
  EXPECT_EQ(e.where().line, 10);
  EXPECT_EQ(e.where().column, 2);
  EXPECT_EQ(e.key(), "agnet");
  EXPECT_CONTAINS(e.message(), "unknown section `agnet`");
  EXPECT_EQ(e.hint(), "did you mean `agent`?");

  const ConfigError far =
      Catch([&] { Load(std::string("zzzzzz = 1\n") + kMinimal); });
  EXPECT_EQ(far.where().line, 1);
  EXPECT_CONTAINS(far.hint(), "allowed: extends, experiment, env");
}

TEST_F(ConfigTest, MissingComponents) {
  ConfigError e = Catch(
      [&] { Load("[experiment]\nname = \"x\"\n[agent]\nplugin = \"b\"\n"); });
  EXPECT_EQ(e.where().file, ExpPath());
  EXPECT_EQ(e.key(), "env");
  EXPECT_CONTAINS(e.message(), "missing [env] table");
  EXPECT_CONTAINS(e.hint(), "plugin = \"circular_mwm\"");
  EXPECT_CONTAINS(e.what(), ExpPath() + ": error: missing [env] table");

  e = Catch(
      [&] { Load("[experiment]\nname = \"x\"\n[env]\nplugin = \"b\"\n"); });
  EXPECT_EQ(e.key(), "agent");
  EXPECT_CONTAINS(e.hint(), "plugin = \"random\"");

  e = Catch([&] {
    Load(
        "[experiment]\nname = \"x\"\n[env]\nradius = 1\n[agent]\nplugin = "
        "\"b\"\n");
  });
  EXPECT_EQ(e.key(), "env.plugin");
  EXPECT_EQ(e.where().line, 3);
  EXPECT_CONTAINS(e.message(), "`env` has no `plugin`");
  EXPECT_CONTAINS(e.hint(), "plugin = \"circular_mwm\"");

  e = Catch([&] {
    Load(
        "[experiment]\nname = \"x\"\n[env]\nplugin = 3\n[agent]\nplugin = "
        "\"b\"\n");
  });
  EXPECT_EQ(e.key(), "env.plugin");
  EXPECT_EQ(e.where().line, 4);
  EXPECT_EQ(e.where().column, 10);

  e = Catch([&] {
    Load("env = 3\n[experiment]\nname = \"x\"\n[agent]\nplugin = \"b\"\n");
  });
  EXPECT_EQ(e.key(), "env");
  EXPECT_CONTAINS(e.message(), "must be a table");
}

TEST_F(ConfigTest, PluginParamsAndLocations) {
  const Experiment e = Load(R"([experiment]
name = "p"
[env]
plugin = "circular_mwm"
radius = 12
platform_radius = 0.75
walls = true
shape = "circle"
ints = [1, 2, 3]
mixed = [1, 2.5]
names = ["a", "b"]
empty = []
[agent]
  plugin = "random"
)");
  ASSERT_EQ(e.trials.size(), 1u);
  const ComponentConfig& env = e.trials[0].env;
  EXPECT_EQ(env.plugin_where.file, ExpPath());
  EXPECT_EQ(env.plugin_where.line, 4);
  EXPECT_EQ(env.plugin_where.column, 10);
  EXPECT_EQ(env.table_where.line, 3);
  EXPECT_EQ(env.table_where.column, 1);
  ASSERT_EQ(env.params.size(), 8u);
  EXPECT_EQ(env.params.at("radius").value, ParamValue(int64_t{12}));
  EXPECT_EQ(env.params.at("radius").where.line, 5);
  EXPECT_EQ(env.params.at("radius").where.column, 10);
  EXPECT_EQ(env.params.at("radius").where.file, ExpPath());
  EXPECT_EQ(env.params.at("platform_radius").value, ParamValue(0.75));
  EXPECT_EQ(env.params.at("platform_radius").where.line, 6);
  EXPECT_EQ(env.params.at("platform_radius").where.column, 19);
  EXPECT_EQ(env.params.at("walls").value, ParamValue(true));
  EXPECT_EQ(env.params.at("shape").value, ParamValue(std::string("circle")));
  EXPECT_EQ(env.params.at("ints").value,
            ParamValue(std::vector<int64_t>{1, 2, 3}));
  EXPECT_EQ(env.params.at("mixed").value,
            ParamValue(std::vector<double>{1.0, 2.5}));
  EXPECT_EQ(env.params.at("names").value,
            ParamValue(std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(TypeOf(env.params.at("empty").value), ParamType::kFloatArray);
  EXPECT_EQ(e.trials[0].agent.plugin_where.line, 14);
  EXPECT_EQ(e.trials[0].agent.plugin_where.column, 12);
}

struct BadParam {
  std::string line;  // line 5 of the file, inside [env]
  int column;
  std::string message_part;
};

TEST_F(ConfigTest, PluginParamErrors) {
  const std::vector<BadParam> cases = {
      {"size = { x = 1 }", 8, "is a table"},
      {"day = 1979-05-27", 7, "is a date"},
      {"mixed = [\"a\", 1]", 15, "mixes the string \"a\" and the integer 1"},
      {"flags = [true, false]", 10, "array of booleans"},
      {"nested = [[1, 2], [3]]", 11, "element 0 of `env.nested` is an array"},
      {"tables = [{a = 1}]", 11, "is a table"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.line);
    const ConfigError e = Catch([&] {
      Load("[experiment]\nname = \"x\"\n[env]\nplugin = \"a\"\n" + c.line +
           "\n[agent]\nplugin = \"b\"\n");
    });
    EXPECT_EQ(e.where().file, ExpPath());
    EXPECT_EQ(e.where().line, 5);
    EXPECT_EQ(e.where().column, c.column);
    EXPECT_EQ(e.key(), "env." + c.line.substr(0, c.line.find(' ')));
    EXPECT_CONTAINS(e.message(), c.message_part);
    EXPECT_FALSE(e.hint().empty());
  }
  // A sub-table [env.sub]: located at its header.
  const ConfigError e = Catch([&] {
    Load(
        "[experiment]\nname = \"x\"\n[env]\nplugin = \"a\"\n[env.sub]\nx = "
        "1\n[agent]\nplugin = \"b\"\n");
  });
  EXPECT_EQ(e.where().line, 5);
  EXPECT_EQ(e.key(), "env.sub");
  EXPECT_CONTAINS(e.hint(), "flat");
}

// --- encoders
// ---------------------------------------------------------------------

TEST_F(ConfigTest, SingleEncoderTable) {
  const Experiment e =
      Load(std::string(kMinimal) +
           "[encoder]\nplugin = \"sightlines_raw\"\nrays = 16\n");
  ASSERT_EQ(e.trials[0].encoders.size(), 1u);
  const ComponentConfig& enc = e.trials[0].encoders[0];
  EXPECT_EQ(enc.plugin, "sightlines_raw");
  EXPECT_EQ(enc.params.at("rays").value, ParamValue(int64_t{16}));
  EXPECT_EQ(enc.table_where.line, 10);
  EXPECT_EQ(enc.params.at("rays").where.line, 12);
}

TEST_F(ConfigTest, EncoderChain) {
  const Experiment e = Load(std::string(kMinimal) + R"(
[[encoder]]
plugin = "sightlines_raw"
rays = 16
[[encoder]]
plugin = "normalize"
scale = 2.0
)");
  ASSERT_EQ(e.trials[0].encoders.size(), 2u);
  EXPECT_EQ(e.trials[0].encoders[0].plugin, "sightlines_raw");
  EXPECT_EQ(e.trials[0].encoders[1].plugin, "normalize");
  EXPECT_EQ(e.trials[0].encoders[1].params.at("scale").value, ParamValue(2.0));
  EXPECT_EQ(e.trials[0].encoders[1].table_where.line, 14);
  EXPECT_EQ(e.trials[0].encoders[1].params.at("scale").where.line, 16);

  const Experiment none = Load("encoder = []\n" + std::string(kMinimal));
  EXPECT_TRUE(none.trials[0].encoders.empty());
}

TEST_F(ConfigTest, EncoderErrors) {
  ConfigError e = Catch([&] {
    Load(std::string(kMinimal) +
         "[[encoder]]\nplugin = \"a\"\n[[encoder]]\nrays = 3\n");
  });
  EXPECT_EQ(e.key(), "encoder.1.plugin");
  EXPECT_EQ(e.where().line, 12);
  EXPECT_CONTAINS(e.hint(), "plugin = \"sightlines_raw\"");

  e = Catch([&] { Load("encoder = 3\n" + std::string(kMinimal)); });
  EXPECT_EQ(e.key(), "encoder");
  EXPECT_CONTAINS(e.message(), "a table or an array of tables");

  e = Catch([&] { Load("encoder = [1]\n" + std::string(kMinimal)); });
  EXPECT_EQ(e.key(), "encoder.0");
}

// --- TOML syntax and files
// ----------------------------------------------------------

TEST_F(ConfigTest, SyntaxErrorLocation) {
  const ConfigError e =
      Catch([&] { Load("[experiment]\nname = \"x\"\nepisodes = = 3\n"); });
  EXPECT_EQ(e.where().file, ExpPath());
  EXPECT_EQ(e.where().line, 3);
  EXPECT_GT(e.where().column, 0);
  EXPECT_FALSE(e.message().empty());
  EXPECT_CONTAINS(e.hint(), "not valid TOML");
  EXPECT_CONTAINS(e.what(), ExpPath() + ":3:");
}

TEST_F(ConfigTest, MissingFile) {
  const ConfigError e = Catch([&] { LoadExperiment(dir_ / "nope.toml"); });
  EXPECT_EQ(e.where().file, (dir_ / "nope.toml").string());
  EXPECT_CONTAINS(e.message(), "no such file");
  const ConfigError d = Catch([&] { LoadExperiment(dir_); });
  EXPECT_CONTAINS(d.message(), "not a regular file");
}

// --- extends
// ---------------------------------------------------------------------

TEST_F(ConfigTest, ExtendsMergesAndKeepsLocations) {
  const fs::path base = Write("common/base.toml", R"([experiment]
name = "base"
seeds = [0, 1]
episodes = 50
[env]
plugin = "circular_mwm"
radius = 10
platform_radius = 0.5
[agent]
plugin = "random"
)");
  (void)base;
  const Experiment e = Load(R"(extends = ["common/base.toml"]
[experiment]
name = "child"
[env]
platform_radius = 0.75
)");
  EXPECT_EQ(e.settings.name, "child");
  EXPECT_EQ(e.settings.episodes, 50);
  EXPECT_EQ(e.settings.seeds, (std::vector<uint64_t>{0, 1}));
  ASSERT_EQ(e.trials.size(), 2u);
  const ComponentConfig& env = e.trials[0].env;
  EXPECT_EQ(env.plugin, "circular_mwm");
  const std::string base_path = (dir_ / "common/base.toml").string();
  EXPECT_EQ(env.plugin_where.file, base_path);
  EXPECT_EQ(env.params.at("radius").value, ParamValue(int64_t{10}));
  EXPECT_EQ(env.params.at("radius").where.file, base_path);
  EXPECT_EQ(env.params.at("radius").where.line, 7);
  EXPECT_EQ(env.params.at("platform_radius").value, ParamValue(0.75));
  EXPECT_EQ(env.params.at("platform_radius").where.file, ExpPath());
  EXPECT_EQ(env.params.at("platform_radius").where.line, 5);
  EXPECT_EQ(env.params.at("platform_radius").where.column, 19);

  // The merged document: no `extends`, the child's values, the base's rest.
  const toml::table merged = toml::parse(e.merged_toml);
  EXPECT_FALSE(merged.contains("extends"));
  EXPECT_EQ(merged["experiment"]["name"].value<std::string>(), "child");
  EXPECT_EQ(merged["experiment"]["episodes"].value<int64_t>(), 50);
  EXPECT_EQ(merged["env"]["platform_radius"].value<double>(), 0.75);
  EXPECT_EQ(merged["env"]["radius"].value<int64_t>(), 10);
  EXPECT_EQ(merged["agent"]["plugin"].value<std::string>(), "random");
}

TEST_F(ConfigTest, ExtendsChainInOrderAndRecursive) {
  Write("a.toml",
        "[experiment]\nname = \"a\"\nepisodes = 1\n[env]\nplugin "
        "= \"circular_mwm\"\nx = 1\n");
  // sub/b.toml extends ../a.toml: relative to sub/.
  Write("sub/b.toml",
        "extends = \"../a.toml\"\n[experiment]\nepisodes = "
        "2\n[agent]\nplugin = \"random\"\n");
  Write("c.toml", "[experiment]\nepisodes = 3\n[env]\ny = 2\n");
  Experiment e = Load("extends = [\"sub/b.toml\", \"c.toml\"]\n");
  EXPECT_EQ(e.settings.name, "a");
  EXPECT_EQ(e.settings.episodes, 3);  // c.toml, the later base, wins
  EXPECT_EQ(e.trials[0].env.params.size(), 2u);
  EXPECT_EQ(e.trials[0].agent.plugin, "random");

  e = Load("extends = [\"c.toml\", \"sub/b.toml\"]\n");
  EXPECT_EQ(e.settings.episodes, 2);
}

TEST_F(ConfigTest, ExtendsCycle) {
  Write("a.toml", "extends = [\"b.toml\"]\n");
  Write("b.toml", "\nextends = [\"a.toml\"]\n");
  const ConfigError e = Catch([&] { LoadExperiment(dir_ / "a.toml"); });
  EXPECT_EQ(e.key(), "extends");
  EXPECT_EQ(e.where().file, (dir_ / "b.toml").string());
  EXPECT_EQ(e.where().line, 2);
  EXPECT_EQ(e.where().column, 12);
  EXPECT_CONTAINS(e.message(), "cycle");
  EXPECT_CONTAINS(e.message(), (dir_ / "a.toml").string() + " -> " +
                                   (dir_ / "b.toml").string() + " -> " +
                                   (dir_ / "a.toml").string());

  Write("self.toml", "extends = \"self.toml\"\n");
  const ConfigError self = Catch([&] { LoadExperiment(dir_ / "self.toml"); });
  EXPECT_CONTAINS(self.message(), "cycle");
}

TEST_F(ConfigTest, ExtendsErrors) {
  ConfigError e = Catch([&] {
    Load(std::string("extends = [\"base.toml\", \"missing.toml\"]\n") +
         kMinimal);
  });
  // base.toml is missing too and comes first.
  EXPECT_EQ(e.where().line, 1);
  EXPECT_EQ(e.where().column, 12);
  EXPECT_CONTAINS(e.message(), "base.toml");

  Write("base.toml", "");
  e = Catch([&] {
    Load(std::string("extends = [\"base.toml\", \"missing.toml\"]\n") +
         kMinimal);
  });
  EXPECT_EQ(e.where().file, ExpPath());
  EXPECT_EQ(e.where().line, 1);
  EXPECT_EQ(e.where().column, 25);
  EXPECT_EQ(e.key(), "extends");
  EXPECT_CONTAINS(e.message(), "missing.toml");
  EXPECT_CONTAINS(e.message(), "not found");

  e = Catch([&] { Load(std::string("extends = 3\n") + kMinimal); });
  EXPECT_EQ(e.key(), "extends");
  EXPECT_CONTAINS(e.hint(), "extends = [\"base.toml\"]");

  // A syntax error in a base is located in the base.
  Write("broken.toml", "[env\n");
  e = Catch(
      [&] { Load(std::string("extends = \"broken.toml\"\n") + kMinimal); });
  EXPECT_EQ(e.where().file, (dir_ / "broken.toml").string());
  EXPECT_EQ(e.where().line, 1);
}

TEST_F(ConfigTest, ExtendsFromTestData) {
  const fs::path file =
      fs::path(NAVLAB_TEST_DATA_DIR) / "config" / "child.toml";
  const Experiment e = LoadExperiment(file);
  EXPECT_EQ(e.settings.name, "child");
  EXPECT_EQ(e.settings.episodes, 20);
  ASSERT_EQ(e.trials.size(), 2u);
  EXPECT_EQ(e.trials[0].env.plugin, "circular_mwm");
  EXPECT_EQ(e.trials[0].env.params.at("platform_radius").value,
            ParamValue(0.5));
  EXPECT_EQ(e.trials[0].env.params.at("platform_radius").where.file,
            file.string());
  EXPECT_EQ(e.trials[0].env.params.at("radius").where.file,
            (fs::path(NAVLAB_TEST_DATA_DIR) / "config" / "base.toml").string());
}

// --- --set
// -------------------------------------------------------------------------

TEST_F(ConfigTest, SetOverrides) {
  const Experiment e = Load(
      std::string(kMinimal) + "[encoder]\nplugin = \"enc\"\n",
      {"experiment.episodes=12", "env.platform_radius=0.25",
       "experiment.seeds=[1,2]", "env.plugin=square_mwm", "agent.greedy=true",
       "agent.label=\"a b\"", "agent.list=[1, 2.5]", "encoder.rays = 8"});
  EXPECT_EQ(e.settings.episodes, 12);
  EXPECT_EQ(e.settings.seeds, (std::vector<uint64_t>{1, 2}));
  ASSERT_EQ(e.trials.size(), 2u);
  const TrialConfig& t = e.trials[1];
  EXPECT_EQ(t.id, "seed_2");
  EXPECT_EQ(t.experiment.episodes, 12);
  EXPECT_EQ(t.env.plugin, "square_mwm");
  EXPECT_EQ(t.env.plugin_where.file, "--set env.plugin=square_mwm");
  EXPECT_EQ(t.env.plugin_where.line, 0);
  EXPECT_EQ(t.env.params.at("platform_radius").value, ParamValue(0.25));
  EXPECT_EQ(t.env.params.at("platform_radius").where.file,
            "--set env.platform_radius=0.25");
  EXPECT_EQ(t.agent.params.at("greedy").value, ParamValue(true));
  EXPECT_EQ(t.agent.params.at("label").value, ParamValue(std::string("a b")));
  EXPECT_EQ(t.agent.params.at("list").value,
            ParamValue(std::vector<double>{1.0, 2.5}));
  EXPECT_EQ(t.encoders[0].params.at("rays").value, ParamValue(int64_t{8}));

  const toml::table merged = toml::parse(e.merged_toml);
  EXPECT_EQ(merged["experiment"]["episodes"].value<int64_t>(), 12);
  EXPECT_EQ(merged["env"]["plugin"].value<std::string>(), "square_mwm");
}

TEST_F(ConfigTest, SetIntoEncoderChain) {
  const std::string chain = std::string(kMinimal) +
                            "[[encoder]]\nplugin = \"a\"\n[[encoder]]\nplugin "
                            "= \"b\"\nnoise = 0.5\n";
  const Experiment e = Load(chain, {"encoder.1.noise=0.1"});
  ASSERT_EQ(e.trials[0].encoders.size(), 2u);
  EXPECT_EQ(e.trials[0].encoders[1].plugin, "b");
  EXPECT_EQ(e.trials[0].encoders[1].params.at("noise").value, ParamValue(0.1));

  const ConfigError bad = Catch([&] { Load(chain, {"encoder.2.noise=0.1"}); });
  EXPECT_EQ(bad.key(), "encoder.2");
  EXPECT_EQ(bad.where().file, "--set encoder.2.noise=0.1");
  EXPECT_CONTAINS(bad.hint(), "2 element(s)");
}

TEST_F(ConfigTest, SetErrors) {
  ConfigError e = Catch([&] { Load(kMinimal, {"evn.radius=12"}); });
  EXPECT_EQ(e.where().file, "--set evn.radius=12");
  EXPECT_EQ(e.key(), "evn");
  EXPECT_EQ(e.hint(), "did you mean `env`?");
  EXPECT_CONTAINS(e.what(), "--set evn.radius=12: error: unknown section");

  e = Catch([&] { Load(kMinimal, {"experiment.episode=3"}); });
  EXPECT_EQ(e.key(), "experiment.episode");
  EXPECT_EQ(e.hint(), "did you mean `episodes`?");

  e = Catch([&] { Load(kMinimal, {"experiment.episodes=0"}); });
  EXPECT_EQ(e.where().file, "--set experiment.episodes=0");
  EXPECT_EQ(e.key(), "experiment.episodes");

  e = Catch([&] { Load(kMinimal, {"experiment.seeds=[1,"}); });
  EXPECT_EQ(e.key(), "experiment.seeds");
  EXPECT_CONTAINS(e.message(), "cannot parse the value");

  e = Catch([&] { Load(kMinimal, {"episodes"}); });
  EXPECT_CONTAINS(e.message(), "not of the form key=value");

  e = Catch([&] { Load(kMinimal, {"=3"}); });
  EXPECT_CONTAINS(e.message(), "bad key");

  e = Catch([&] { Load(kMinimal, {"env..x=3"}); });
  EXPECT_CONTAINS(e.message(), "bad key");

  e = Catch([&] { Load(kMinimal, {"extends=[\"x.toml\"]"}); });
  EXPECT_EQ(e.key(), "extends");

  e = Catch([&] { Load(kMinimal, {"env.day=1979-05-27"}); });
  EXPECT_EQ(e.key(), "env.day");
  EXPECT_CONTAINS(e.message(), "date");
}

TEST_F(ConfigTest, SetQuotedKeyChangesSweep) {
  const Experiment e =
      Load(std::string(kMinimal) + "[sweep]\n\"env.r\" = [1, 2, 3]\n",
           {"sweep.\"env.r\"=[5]"});
  ASSERT_EQ(e.trials.size(), 1u);
  EXPECT_EQ(e.trials[0].id, "env.r=5/seed_0");
}

// --- sweeps
// -------------------------------------------------------------------------

TEST_F(ConfigTest, SweepExpansion) {
  const Experiment e = Load(std::string(kMinimal) + R"(
[sweep]
"env.platform_radius" = [0.5, 0.75]
"agent.lr" = [1e-4, 3e-4, 1]
)",
                            {"experiment.seeds=[0, 1]"});
  ASSERT_EQ(e.trials.size(), 12u);
  // First key slowest, seeds innermost.
  EXPECT_EQ(e.trials[0].id, "env.platform_radius=0.5,agent.lr=0.0001/seed_0");
  EXPECT_EQ(e.trials[1].id, "env.platform_radius=0.5,agent.lr=0.0001/seed_1");
  EXPECT_EQ(e.trials[2].id, "env.platform_radius=0.5,agent.lr=0.0003/seed_0");
  EXPECT_EQ(e.trials[4].id, "env.platform_radius=0.5,agent.lr=1/seed_0");
  EXPECT_EQ(e.trials[6].id, "env.platform_radius=0.75,agent.lr=0.0001/seed_0");
  EXPECT_EQ(e.trials[11].id, "env.platform_radius=0.75,agent.lr=1/seed_1");
  const TrialConfig& t = e.trials[9];  // radius 0.75, lr 3e-4, seed 1
  ASSERT_EQ(t.sweep_point.size(), 2u);
  EXPECT_EQ(t.sweep_point[0].first, "env.platform_radius");
  EXPECT_EQ(t.sweep_point[0].second, ParamValue(0.75));
  EXPECT_EQ(t.sweep_point[1].first, "agent.lr");
  EXPECT_EQ(t.sweep_point[1].second, ParamValue(3e-4));
  EXPECT_EQ(t.seed, 1u);
  EXPECT_EQ(t.env.params.at("platform_radius").value, ParamValue(0.75));
  // The value is located at the array element.
  EXPECT_EQ(t.env.params.at("platform_radius").where.file, ExpPath());
  EXPECT_EQ(t.env.params.at("platform_radius").where.line, 12);
  EXPECT_EQ(t.env.params.at("platform_radius").where.column, 31);
  EXPECT_EQ(t.agent.params.at("lr").value, ParamValue(3e-4));
  EXPECT_EQ(t.agent.params.at("lr").where.line, 13);
  EXPECT_EQ(t.agent.params.at("lr").where.column, 21);
  EXPECT_EQ(e.trials[4].agent.params.at("lr").value, ParamValue(int64_t{1}));
  // The merged document keeps the sweep.
  const toml::table merged = toml::parse(e.merged_toml);
  EXPECT_TRUE(merged["sweep"]["env.platform_radius"].is_array());
}

TEST_F(ConfigTest, SweepOverPluginKeepsParams) {
  const Experiment e = Load(R"([experiment]
name = "p"
[env]
plugin = "circular_mwm"
[agent]
plugin = "random"
lr = 0.1
[sweep]
"agent.plugin" = ["random", "oracle"]
"experiment.episodes" = [5]
)");
  ASSERT_EQ(e.trials.size(), 2u);
  EXPECT_EQ(e.trials[0].id, "agent.plugin=random,experiment.episodes=5/seed_0");
  EXPECT_EQ(e.trials[1].id, "agent.plugin=oracle,experiment.episodes=5/seed_0");
  EXPECT_EQ(e.trials[1].agent.plugin, "oracle");
  EXPECT_EQ(e.trials[1].agent.plugin_where.line, 9);
  EXPECT_EQ(e.trials[1].agent.plugin_where.column, 29);
  EXPECT_EQ(e.trials[1].agent.params.at("lr").value, ParamValue(0.1));
  EXPECT_EQ(e.trials[1].experiment.episodes, 5);
  EXPECT_EQ(e.trials[1].sweep_point[0].second,
            ParamValue(std::string("oracle")));
  EXPECT_EQ(e.settings.episodes, 100);  // the base document's value
}

TEST_F(ConfigTest, SweepEncoders) {
  const std::string chain =
      std::string(kMinimal) +
      "[[encoder]]\nplugin = \"a\"\n[[encoder]]\nplugin = \"b\"\n";
  const Experiment e =
      Load(chain + "[sweep]\n\"encoder.1.noise\" = [0.1, 0.2]\n");
  ASSERT_EQ(e.trials.size(), 2u);
  EXPECT_EQ(e.trials[1].id, "encoder.1.noise=0.2/seed_0");
  EXPECT_EQ(e.trials[1].encoders[1].params.at("noise").value, ParamValue(0.2));
  EXPECT_TRUE(e.trials[1].encoders[0].params.empty());

  const Experiment single =
      Load(std::string(kMinimal) +
           "[encoder]\nplugin = \"a\"\n[sweep]\n\"encoder.rays\" = [4, 8]\n");
  EXPECT_EQ(single.trials[1].encoders[0].params.at("rays").value,
            ParamValue(int64_t{8}));

  ConfigError err =
      Catch([&] { Load(chain + "[sweep]\n\"encoder.noise\" = [0.1]\n"); });
  EXPECT_CONTAINS(err.message(), "which encoder");
  err = Catch([&] { Load(chain + "[sweep]\n\"encoder.5.noise\" = [0.1]\n"); });
  EXPECT_CONTAINS(err.message(), "no element 5");
  EXPECT_EQ(err.where().line, 15);
  err = Catch([&] {
    Load(std::string(kMinimal) +
         "[encoder]\nplugin = \"a\"\n[sweep]\n\"encoder.0.rays\" = [4]\n");
  });
  EXPECT_CONTAINS(err.message(), "single table");
  err = Catch([&] {
    Load(std::string(kMinimal) + "[sweep]\n\"encoder.rays\" = [4]\n");
  });
  EXPECT_CONTAINS(err.message(), "does not define");
  err = Catch([&] { Load(chain + "[sweep]\n\"encoder.x.noise\" = [0.1]\n"); });
  EXPECT_CONTAINS(err.message(), "chain index");
}

TEST_F(ConfigTest, SweepLabelsAreFileSafe) {
  const Experiment e = Load(std::string(kMinimal) + R"(
[sweep]
"env.map" = ["a/b", "c d"]
"env.start" = [[1, 2]]
"env.names" = [["x", "y"]]
)");
  ASSERT_EQ(e.trials.size(), 2u);
  EXPECT_EQ(e.trials[0].id,
            "env.map=a_b,env.start=[1,2],env.names=[x,y]/seed_0");
  EXPECT_EQ(e.trials[1].id,
            "env.map=c_d,env.start=[1,2],env.names=[x,y]/seed_0");
  EXPECT_EQ(e.trials[0].sweep_point[0].second, ParamValue(std::string("a/b")));
  EXPECT_EQ(e.trials[0].sweep_point[1].second,
            ParamValue(std::vector<int64_t>{1, 2}));

  // Collisions after sanitising are refused.
  const ConfigError c = Catch([&] {
    Load(std::string(kMinimal) + "[sweep]\n\"env.map\" = [\"a/b\", \"a_b\"]\n");
  });
  EXPECT_CONTAINS(c.message(), "share the folder");

  // Long labels are cut and hashed.
  const std::string long_a(300, 'a');
  const Experiment l =
      Load(std::string(kMinimal) + "[sweep]\n\"env.map\" = [\"" + long_a +
           "\", \"" + long_a + "b\"]\n");
  const std::string first = l.trials[0].id.substr(0, l.trials[0].id.find('/'));
  EXPECT_LE(first.size(), 200u);
  EXPECT_NE(l.trials[0].id, l.trials[1].id);
}

struct BadSweep {
  std::string entry;  // the line after [sweep] (line 12)
  int line;
  int column;
  std::string key;
  std::string message_part;
  std::string hint_part;
};

TEST_F(ConfigTest, SweepErrors) {
  const std::vector<BadSweep> cases = {
      {"\"evn.radius\" = [1]", 12, 1, "sweep.\"evn.radius\"",
       "unknown section `evn`", "did you mean `env`?"},
      {"\"episodes\" = [1]", 12, 1, "sweep.\"episodes\"", "names no section",
       "did you mean `experiment.episodes`?"},
      {"\"env.radius\" = 3", 12, 16, "sweep.\"env.radius\"", "must be an array",
       "\"env.radius\" = [0.5, 0.75]"},
      {"\"env.radius\" = []", 12, 16, "sweep.\"env.radius\"", "has no values",
       "list the values"},
      {"\"env.radius\" = [1, 2, 1]", 12, 23, "sweep.\"env.radius\"",
       "lists 1 twice", "once"},
      {"\"env.radius\" = [{a = 1}]", 12, 17, "env.radius", "is a table", ""},
      {"\"experiment.seeds\" = [[1]]", 12, 1, "sweep.\"experiment.seeds\"",
       "cannot vary", "every seed"},
      {"\"experiment.episode\" = [1]", 12, 1, "sweep.\"experiment.episode\"",
       "unknown key", "did you mean `episodes`?"},
      {"\"env.a.b\" = [1]", 12, 1, "sweep.\"env.a.b\"", "too many parts",
       "flat"},
      {"\"env.\" = [1]", 12, 1, "sweep.\"env.\"", "empty part", ""},
      {"\"variant.name\" = [1]", 12, 1, "sweep.\"variant.name\"",
       "cannot sweep over [variant]", ""},
      {"\"experiment.episodes\" = [2, 0]", 12, 29, "experiment.episodes",
       "an integer >= 1", "episodes"},
      {"\"agent.plugin\" = [\"a\", 3]", 12, 24, "agent.plugin", "a plugin name",
       "plugin = \"random\""},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.entry);
    const ConfigError e = Catch(
        [&] { Load(std::string(kMinimal) + "\n[sweep]\n" + c.entry + "\n"); });
    EXPECT_EQ(e.where().file, ExpPath());
    EXPECT_EQ(e.where().line, c.line);
    EXPECT_EQ(e.where().column, c.column);
    EXPECT_EQ(e.key(), c.key);
    EXPECT_CONTAINS(e.message(), c.message_part);
    EXPECT_CONTAINS(e.hint(), c.hint_part);
  }
  // The errors found in one sweep point name it.
  const ConfigError e = Catch([&] {
    Load(std::string(kMinimal) +
         "\n[sweep]\n\"experiment.episodes\" = [2, 0]\n");
  });
  EXPECT_CONTAINS(e.message(), "(sweep point experiment.episodes=0)");

  const ConfigError t =
      Catch([&] { Load("sweep = 1\n" + std::string(kMinimal)); });
  EXPECT_EQ(t.key(), "sweep");
}

TEST_F(ConfigTest, SetConflictsWithSweep) {
  const ConfigError e = Catch([&] {
    Load(std::string(kMinimal) + "[sweep]\n\"env.radius\" = [1, 2]\n",
         {"env.radius=3"});
  });
  EXPECT_EQ(e.where().file, "--set env.radius=3");
  EXPECT_EQ(e.key(), "env.radius");
  EXPECT_CONTAINS(e.message(), "swept");
  EXPECT_CONTAINS(e.hint(), "sweep.\"env.radius\"");
}

// --- variants
// -----------------------------------------------------------------------

const char* kVariants = R"([experiment]
name = "shapes"
seeds = [0, 1]
[env]
plugin = "circular_mwm"
radius = 10
[agent]
plugin = "random"

[[variant]]
name = "circle"

[[variant]]
name = "square"
env.plugin = "square_mwm"
experiment.episodes = 5
)";

TEST_F(ConfigTest, VariantsMergeAndIds) {
  const Experiment e = Load(kVariants);
  EXPECT_EQ(e.variants, (std::vector<std::string>{"circle", "square"}));
  ASSERT_EQ(e.trials.size(), 4u);
  EXPECT_EQ(e.trials[0].id, "circle/seed_0");
  EXPECT_EQ(e.trials[1].id, "circle/seed_1");
  EXPECT_EQ(e.trials[2].id, "square/seed_0");
  EXPECT_EQ(e.trials[3].id, "square/seed_1");
  EXPECT_EQ(e.trials[0].variant, "circle");
  EXPECT_EQ(e.trials[0].env.plugin, "circular_mwm");
  EXPECT_EQ(e.trials[0].experiment.episodes, 100);
  const TrialConfig& sq = e.trials[3];
  EXPECT_EQ(sq.variant, "square");
  EXPECT_EQ(sq.env.plugin, "square_mwm");
  EXPECT_EQ(sq.env.plugin_where.line, 15);
  EXPECT_EQ(sq.env.plugin_where.column, 14);
  EXPECT_EQ(sq.env.params.at("radius").value, ParamValue(int64_t{10}));
  EXPECT_EQ(sq.experiment.episodes, 5);
  EXPECT_EQ(sq.experiment.name, "shapes");
  EXPECT_EQ(e.settings.episodes, 100);
}

TEST_F(ConfigTest, VariantsWithSweepAndSet) {
  const Experiment e =
      Load(std::string(kVariants) + "[sweep]\n\"env.radius\" = [1, 2]\n",
           {"experiment.episodes=9", "experiment.seeds=[7]"});
  ASSERT_EQ(e.trials.size(), 4u);
  EXPECT_EQ(e.trials[0].id, "circle/env.radius=1/seed_7");
  EXPECT_EQ(e.trials[1].id, "circle/env.radius=2/seed_7");
  EXPECT_EQ(e.trials[2].id, "square/env.radius=1/seed_7");
  EXPECT_EQ(e.trials[3].id, "square/env.radius=2/seed_7");
  // --set wins over the variant.
  EXPECT_EQ(e.trials[3].experiment.episodes, 9);
  EXPECT_EQ(e.trials[3].env.plugin, "square_mwm");
  EXPECT_EQ(e.trials[3].env.params.at("radius").value, ParamValue(int64_t{2}));
}

TEST_F(ConfigTest, VariantsMaySupplyComponentsAndSeeds) {
  const Experiment e = Load(R"([experiment]
name = "v"
[agent]
plugin = "random"
[[variant]]
name = "a"
env.plugin = "circular_mwm"
experiment.seeds = [3]
[[variant]]
name = "b"
[variant.env]
plugin = "square_mwm"
side = 2.0
)");
  ASSERT_EQ(e.trials.size(), 2u);
  EXPECT_EQ(e.trials[0].id, "a/seed_3");
  EXPECT_EQ(e.trials[1].id, "b/seed_0");
  EXPECT_EQ(e.trials[1].env.params.at("side").value, ParamValue(2.0));
  EXPECT_EQ(e.trials[1].env.params.at("side").where.line, 13);

  // A variant without an env then fails, naming the variant.
  const ConfigError err = Catch([&] {
    Load(
        "[experiment]\nname = \"v\"\n[agent]\nplugin = \"random\"\n"
        "[[variant]]\nname = \"a\"\n");
  });
  EXPECT_EQ(err.key(), "env");
  EXPECT_CONTAINS(err.message(), "missing [env] table (variant \"a\")");
}

TEST_F(ConfigTest, VariantChangesEncoderChainElement) {
  const Experiment e = Load(std::string(kMinimal) + R"(
[[encoder]]
plugin = "a"
[[encoder]]
plugin = "b"
noise = 0.5
[[variant]]
name = "quiet"
encoder.1.noise = 0.0
[[variant]]
name = "one"
encoder = [{ plugin = "c" }]
)");
  ASSERT_EQ(e.trials.size(), 2u);
  ASSERT_EQ(e.trials[0].encoders.size(), 2u);
  EXPECT_EQ(e.trials[0].encoders[1].plugin, "b");
  EXPECT_EQ(e.trials[0].encoders[1].params.at("noise").value, ParamValue(0.0));
  ASSERT_EQ(e.trials[1].encoders.size(), 1u);
  EXPECT_EQ(e.trials[1].encoders[0].plugin, "c");
}

struct BadVariant {
  std::string text;  // appended to kMinimal (10 lines)
  int line;
  int column;
  std::string key;
  std::string message_part;
  std::string hint_part;
};

TEST_F(ConfigTest, VariantErrors) {
  const std::vector<BadVariant> cases = {
      {"[[variant]]\nname = \"a\"\n[[variant]]\nname = \"a\"\n", 13, 8,
       "variant.1.name", "duplicate variant name \"a\"", ":11:8"},
      {"[[variant]]\nname = \"a/b\"\n", 11, 8, "variant.0.name",
       "not a valid folder name", "letters, digits"},
      {"[[variant]]\nname = \"\"\n", 11, 8, "variant.0.name",
       "not a valid folder name", ""},
      {"[[variant]]\nname = \"..\"\n", 11, 8, "variant.0.name",
       "not a valid folder name", ""},
      {"[[variant]]\nname = 3\n", 11, 8, "variant.0.name", "must be a string",
       "name = \"square\""},
      {"[[variant]]\nenv.plugin = \"x\"\n", 10, 1, "variant.0.name",
       "has no `name`", "unique name"},
      {"[[variant]]\nname = \"a\"\nenb.plugin = \"x\"\n", 12, 1,
       "variant.0.enb", "unknown key `enb`", "did you mean `env`?"},
      {"[[variant]]\nname = \"a\"\nsweep.x = 1\n", 12, 1, "variant.0.sweep",
       "cannot appear inside a variant", ""},
      {"[[variant]]\nname = \"a\"\nexperiment.name = \"b\"\n", 12, 12,
       "variant.0.experiment.name", "cannot change `experiment.name`", ""},
      {"[variant]\nname = \"a\"\n", 10, 1, "variant", "an array of tables",
       "[[variant]]"},
      {"[[variant]]\nname = \"a\"\n[[variant]]\n[[variant.env]]\n", 12, 1,
       "variant.1.name", "has no `name`", ""},
      {"[[variant]]\nname = \"a\"\nexperiment.episodes = 0\n", 12, 23,
       "experiment.episodes", "got 0 (variant \"a\")", ""},
      {"[[variant]]\nname = \"a\"\nexperiment.episod = 2\n", 12, 12,
       "experiment.episod", "unknown key", "did you mean `episodes`?"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.text);
    const ConfigError e = Catch([&] { Load(std::string(kMinimal) + c.text); });
    EXPECT_EQ(e.where().file, ExpPath());
    EXPECT_EQ(e.where().line, c.line);
    EXPECT_EQ(e.where().column, c.column);
    EXPECT_EQ(e.key(), c.key);
    EXPECT_CONTAINS(e.message(), c.message_part);
    EXPECT_CONTAINS(e.hint(), c.hint_part);
  }
  const ConfigError e =
      Catch([&] { Load("variant = [1]\n" + std::string(kMinimal)); });
  EXPECT_EQ(e.where().line, 1);
  EXPECT_EQ(e.where().column, 12);
  EXPECT_EQ(e.key(), "variant.0");
  EXPECT_CONTAINS(e.message(), "must be a table");
}

// --- merged document
// -----------------------------------------------------------

TEST_F(ConfigTest, MergedTomlRoundTrips) {
  Write("base.toml", R"([experiment]
name = "rt"
seeds = [2, 1]
[env]
plugin = "circular_mwm"
walls = ["n", "s"]
[agent]
plugin = "random"
)");
  const Experiment e = Load(R"(extends = "base.toml"
[experiment]
description = "quote \" backslash \\ tab \t"
[env]
start = [0.5, -1]
"odd key" = 1
[[encoder]]
plugin = "a"
[[encoder]]
plugin = "b"
inline = []
[sweep]
"env.z" = [2, 1]
"agent.a" = ["x", "y"]
"env.b" = [1.5, 1e-10]
[[variant]]
name = "one"
[[variant]]
name = "two"
env.plugin = "square_mwm"
encoder.0.rays = 3
)",
                            {"agent.lr=0.5"});
  // Keys keep their order (not sorted).
  const std::string& text = e.merged_toml;
  EXPECT_LT(text.find("\"env.z\""), text.find("\"agent.a\""));
  EXPECT_LT(text.find("\"agent.a\""), text.find("\"env.b\""));
  EXPECT_LT(text.find("[experiment]"), text.find("[env]"));
  EXPECT_NO_THROW((void)toml::parse(text)) << text;

  const fs::path again = Write("merged.toml", text);
  const Experiment r = LoadExperiment(again);
  EXPECT_EQ(r.settings.description, e.settings.description);
  EXPECT_EQ(r.settings.description, "quote \" backslash \\ tab \t");
  EXPECT_EQ(r.variants, e.variants);
  ASSERT_EQ(r.trials.size(), e.trials.size());
  ASSERT_EQ(e.trials.size(), 32u);
  for (size_t k = 0; k < e.trials.size(); ++k) {
    SCOPED_TRACE(e.trials[k].id);
    const TrialConfig& a = e.trials[k];
    const TrialConfig& b = r.trials[k];
    EXPECT_EQ(a.id, b.id);
    EXPECT_EQ(a.sweep_point, b.sweep_point);
    EXPECT_EQ(a.seed, b.seed);
    EXPECT_EQ(a.env.plugin, b.env.plugin);
    EXPECT_EQ(a.agent.plugin, b.agent.plugin);
    ASSERT_EQ(a.encoders.size(), b.encoders.size());
    auto values = [](const ComponentConfig& c) {
      std::map<std::string, ParamValue> out;
      for (const auto& [name, v] : c.params) out[name] = v.value;
      return out;
    };
    EXPECT_EQ(values(a.env), values(b.env));
    EXPECT_EQ(values(a.agent), values(b.agent));
    for (size_t i = 0; i < a.encoders.size(); ++i) {
      EXPECT_EQ(a.encoders[i].plugin, b.encoders[i].plugin);
      EXPECT_EQ(values(a.encoders[i]), values(b.encoders[i]));
    }
    EXPECT_EQ(a.experiment.seeds, b.experiment.seeds);
  }
  EXPECT_EQ(e.trials[0].id, "one/env.z=2,agent.a=x,env.b=1.5/seed_2");
  EXPECT_EQ(e.trials.back().id, "two/env.z=1,agent.a=y,env.b=1e-10/seed_1");
  EXPECT_EQ(e.trials.back().encoders[0].params.at("rays").value,
            ParamValue(int64_t{3}));
  EXPECT_EQ(e.trials.back().agent.params.at("lr").value, ParamValue(0.5));
}

// --- robustness
// -----------------------------------------------------------------------

TEST_F(ConfigTest, BadDocumentsThrowConfigErrors) {
  const std::vector<std::string> docs = {
      "",
      "\x01\x02",
      "[experiment]\nname = \"x\"\n[env]\nplugin = \"a\"\n[agent]\nplugin = "
      "\"b\"\n[[encoder]]\n[[encoder]]\nplugin = 1\n",
      std::string(kMinimal) + "[sweep]\n\"agent.plugin\" = [[\"a\"]]\n",
      std::string(kMinimal) + "[sweep]\n\"agent.x\" = [1979-05-27]\n",
      "variant = []\nsweep = {}\n" + std::string(kMinimal) + "[[encoder]]\n",
      std::string(kMinimal) + "[[variant]]\nname = \"a\"\nexperiment = 1\n",
      std::string(kMinimal) + "[[variant]]\nname = \"a\"\nencoder.0.x = 1\n",
      std::string(kMinimal) + "extends = []\n[experiment.sub]\nx = 1\n",
  };
  for (const auto& doc : docs) {
    SCOPED_TRACE(doc);
    try {
      Load(doc);
    } catch (const ConfigError& e) {
      EXPECT_FALSE(e.message().empty());
    } catch (const std::exception& e) {
      ADD_FAILURE() << "not a ConfigError: " << e.what();
    }
  }
  // Empty sweep table, empty variant list: plain experiment.
  const Experiment e =
      Load("variant = []\nsweep = {}\n" + std::string(kMinimal));
  ASSERT_EQ(e.trials.size(), 1u);
  EXPECT_EQ(e.trials[0].id, "seed_0");
}

// --- ParseParamOverrides
// ----------------------------------------------------------

TEST(ParseParamOverrides, Values) {
  const auto values = ParseParamOverrides(
      {"radius=12", "scale = 0.5", "shape=square", "list=[1, 2]", "on=true",
       "name=\"x y\"", "radius=13"});
  ASSERT_EQ(values.size(), 6u);
  EXPECT_EQ(values.at("radius").value, ParamValue(int64_t{13}));  // last wins
  EXPECT_EQ(values.at("radius").where.file, "--set radius=13");
  EXPECT_EQ(values.at("scale").value, ParamValue(0.5));
  EXPECT_EQ(values.at("shape").value, ParamValue(std::string("square")));
  EXPECT_EQ(values.at("list").value, ParamValue(std::vector<int64_t>{1, 2}));
  EXPECT_EQ(values.at("on").value, ParamValue(true));
  EXPECT_EQ(values.at("name").value, ParamValue(std::string("x y")));
  EXPECT_TRUE(ParseParamOverrides({}).empty());
}

TEST(ParseParamOverrides, Errors) {
  ConfigError e = Catch([] { ParseParamOverrides({"env.radius=12"}); });
  EXPECT_EQ(e.where().file, "--set env.radius=12");
  EXPECT_EQ(e.key(), "env.radius");
  EXPECT_CONTAINS(e.hint(), "--set radius=12");

  e = Catch([] { ParseParamOverrides({"radius"}); });
  EXPECT_CONTAINS(e.message(), "key=value");

  e = Catch([] { ParseParamOverrides({"size={x=1}"}); });
  EXPECT_EQ(e.key(), "size");
  EXPECT_CONTAINS(e.message(), "is a table");

  e = Catch([] { ParseParamOverrides({"list=[1, \"a\"]"}); });
  EXPECT_CONTAINS(e.message(), "mixes");
}

}  // namespace
}  // namespace navlab
