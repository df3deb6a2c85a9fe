// The conformance suite: every registered environment, encoder and agent
// plugin goes through the same checks (OpenSpiel basic_tests, dm_env's
// EnvironmentTestMixin, Gymnasium's env_checker). A new plugin is covered as
// soon as it is built into the plugin folder.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>

#include "navlab/random.h"
#include "navlab/safetensors.h"
#include "registry.h"
#include "runner.h"
#include "testing/allocation_counter.h"

namespace navlab {
namespace {

const Registry& TheRegistry() {
  static const Registry registry = Registry::LoadDefault();
  return registry;
}

std::vector<std::string> Names(PluginKind kind) {
  std::vector<std::string> names;
  for (const auto* p : TheRegistry().List(kind)) names.push_back(p->descriptor->name);
  return names;
}

ParamSet Defaults(const std::string& name) {
  const PluginDescriptor& d = *TheRegistry().Find(name)->descriptor;
  return ResolveParams(name, d.params, d.presets, {});
}

std::shared_ptr<Environment> MakeEnv(const std::string& name, uint64_t seed = 7) {
  return TheRegistry().MakeEnv(name, Defaults(name), EnvContext{seed});
}

// --- every plugin: its declared parameters ----------------------------------------

class EveryPlugin : public ::testing::TestWithParam<std::string> {};

TEST_P(EveryPlugin, DescriptorIsComplete) {
  const PluginDescriptor& d = *TheRegistry().Find(GetParam())->descriptor;
  EXPECT_FALSE(d.summary.empty());
  for (const auto& p : d.params) {
    EXPECT_FALSE(p.doc.empty()) << p.name << " has no doc";
    EXPECT_EQ(TypeOf(p.default_value), p.type) << p.name;
    // The default must pass the plugin's own validation.
    EXPECT_NO_THROW(ResolveParams(d.name, d.params, d.presets,
                                  {{p.name, UserValue{p.default_value, {}}}}))
        << p.name;
  }
}

TEST_P(EveryPlugin, UnknownParameterIsRejectedWithAHint) {
  const PluginDescriptor& d = *TheRegistry().Find(GetParam())->descriptor;
  try {
    ResolveParams(d.name, d.params, d.presets,
                  {{"no_such_parameter_xyz", UserValue{int64_t{1}, {"f.toml", 4, 1}}}});
    FAIL() << "accepted an unknown parameter";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("f.toml:4:1"), std::string::npos);
    EXPECT_FALSE(e.hint().empty());
  }
}

TEST_P(EveryPlugin, OutOfRangeAndWrongTypeValuesAreRejected) {
  const PluginDescriptor& d = *TheRegistry().Find(GetParam())->descriptor;
  for (const auto& p : d.params) {
    auto rejects = [&](ParamValue v) {
      EXPECT_THROW(ResolveParams(d.name, d.params, d.presets,
                                 {{p.name, UserValue{std::move(v), {}}}}),
                   ConfigError)
          << d.name << "." << p.name;
    };
    if (p.type == navlab::ParamType::kInt || p.type == navlab::ParamType::kFloat) {
      auto number = [&](double v) -> ParamValue {
        if (p.type == navlab::ParamType::kInt) return static_cast<int64_t>(v);
        return v;
      };
      if (p.min) rejects(number(*p.min - 1.0));
      if (p.max) rejects(number(*p.max + 1.0));
      rejects(std::string("not a number"));
    }
    if (p.type == navlab::ParamType::kString && !p.choices.empty()) {
      rejects(std::string("no-such-choice"));
    }
    if (p.type == navlab::ParamType::kBool) rejects(int64_t{3});
  }
}

INSTANTIATE_TEST_SUITE_P(
    All, EveryPlugin, ::testing::ValuesIn([] {
      std::vector<std::string> all;
      for (auto k : {PluginKind::kEnv, PluginKind::kEncoder, PluginKind::kAgent}) {
        for (auto& n : Names(k)) all.push_back(n);
      }
      return all;
    }()));

// --- environments ---------------------------------------------------------------

class EveryEnv : public ::testing::TestWithParam<std::string> {};

void ExpectWithinSpec(const EnvSpec& spec, const StepResult& r) {
  ASSERT_EQ(r.observation.size(), static_cast<size_t>(spec.observation.size()));
  for (int i = 0; i < spec.observation.size(); ++i) {
    const auto& e = spec.observation.elements[static_cast<size_t>(i)];
    const float v = r.observation[static_cast<size_t>(i)];
    ASSERT_TRUE(std::isfinite(v)) << e.name;
    if (e.kind == ObservationElement::Kind::kContinuous) {
      EXPECT_GE(v, e.low - 1e-4) << e.name;
      EXPECT_LE(v, e.high + 1e-4) << e.name;
    } else {
      EXPECT_EQ(v, std::floor(v)) << e.name;
      EXPECT_GE(v, 0) << e.name;
      EXPECT_LT(v, e.num_categories) << e.name;
    }
  }
  EXPECT_TRUE(std::isfinite(r.reward));
  EXPECT_FALSE(r.terminated && r.truncated);
}

TEST_P(EveryEnv, SpecIsValid) {
  const auto env = MakeEnv(GetParam());
  const EnvSpec& spec = env->spec();
  EXPECT_EQ(spec.name, GetParam());
  EXPECT_GT(spec.observation.size(), 0);
  EXPECT_GT(spec.num_actions, 0);
  EXPECT_EQ(spec.action_names.size(), static_cast<size_t>(spec.num_actions));
  EXPECT_GT(spec.max_episode_steps, 0);
  EXPECT_LE(spec.x_min, spec.x_max);
  EXPECT_LE(spec.y_min, spec.y_max);
  for (const auto& e : spec.observation.elements) {
    EXPECT_FALSE(e.name.empty());
    if (e.kind == ObservationElement::Kind::kCategorical) {
      EXPECT_GT(e.num_categories, 0) << e.name;
    } else {
      EXPECT_LE(e.low, e.high) << e.name;
    }
  }
}

TEST_P(EveryEnv, ResetIsDeterministicUnderASeed) {
  const auto a = MakeEnv(GetParam());
  const auto b = MakeEnv(GetParam());
  StepResult ra, rb;
  a->Reset(42, ra);
  b->Reset(42, rb);
  EXPECT_EQ(ra.observation, rb.observation);
  EXPECT_EQ(ra.info.x, rb.info.x);
  EXPECT_EQ(ra.info.heading, rb.info.heading);
  // And the same instance reset again with that seed starts over.
  a->Step(0, ra);
  a->Reset(42, ra);
  EXPECT_EQ(ra.observation, rb.observation);
}

TEST_P(EveryEnv, EpisodesEndWithinTheLimitAndStayWithinSpec) {
  const auto env = MakeEnv(GetParam());
  const EnvSpec& spec = env->spec();
  Rng rng(5);
  StepResult r;
  for (int episode = 0; episode < 5; ++episode) {
    env->Reset(static_cast<uint64_t>(episode), r);
    ExpectWithinSpec(spec, r);
    int steps = 0;
    while (!r.done()) {
      env->Step(static_cast<int>(rng.UniformInt(static_cast<uint64_t>(spec.num_actions))), r);
      ExpectWithinSpec(spec, r);
      ASSERT_LE(++steps, spec.max_episode_steps) << "episode did not end";
    }
  }
}

TEST_P(EveryEnv, SameSeedsGiveTheSameEpisode) {
  auto run = [&] {
    const auto env = MakeEnv(GetParam(), 3);
    Rng rng(9);
    StepResult r;
    std::vector<float> trace;
    env->Reset(11, r);
    while (!r.done()) {
      env->Step(static_cast<int>(rng.UniformInt(static_cast<uint64_t>(env->spec().num_actions))), r);
      trace.insert(trace.end(), r.observation.begin(), r.observation.end());
      trace.push_back(static_cast<float>(r.reward));
    }
    return trace;
  };
  EXPECT_EQ(run(), run());
}

TEST_P(EveryEnv, StepsDoNotAllocateOnceWarmedUp) {
  const auto env = MakeEnv(GetParam());
  Rng rng(1);
  StepResult r;
  env->Reset(0, r);
  env->Step(0, r);  // the first calls may size the result's vectors
  const long before = test_support::AllocationCount();
  for (int episode = 0; episode < 3; ++episode) {
    env->Reset(static_cast<uint64_t>(episode), r);
    while (!r.done()) {
      env->Step(static_cast<int>(rng.UniformInt(static_cast<uint64_t>(env->spec().num_actions))), r);
    }
  }
  EXPECT_EQ(test_support::AllocationCount(), before);
}

INSTANTIATE_TEST_SUITE_P(All, EveryEnv, ::testing::ValuesIn(Names(PluginKind::kEnv)));

// --- encoders (over every environment) -----------------------------------------------

using EncoderEnv = std::tuple<std::string, std::string>;
class EveryEncoder : public ::testing::TestWithParam<EncoderEnv> {};

TEST_P(EveryEncoder, OutputMatchesItsSpecAndIsDeterministic) {
  const auto& [encoder_name, env_name] = GetParam();
  const auto env = MakeEnv(env_name);
  EncoderContext context{env->spec().observation, &env->spec()};
  const auto a = TheRegistry().MakeEncoder(encoder_name, Defaults(encoder_name), context);
  const auto b = TheRegistry().MakeEncoder(encoder_name, Defaults(encoder_name), context);
  const size_t n = static_cast<size_t>(a->output_spec().size());
  ASSERT_GT(n, 0u);
  std::vector<float> out_a(n), out_b(n);
  StepResult r;
  env->Reset(1, r);
  a->Reset();
  b->Reset();
  int previous = -1;
  Rng rng(2);
  a->Encode(r.observation, previous, out_a);  // warm-up
  const long allocations = test_support::AllocationCount();
  for (int t = 0; t < 50 && !r.done(); ++t) {
    a->Encode(r.observation, previous, out_a);
    b->Encode(r.observation, previous, out_b);
    ASSERT_EQ(out_a, out_b);
    for (float v : out_a) ASSERT_TRUE(std::isfinite(v));
    previous = static_cast<int>(rng.UniformInt(static_cast<uint64_t>(env->spec().num_actions)));
    env->Step(previous, r);
  }
  EXPECT_EQ(test_support::AllocationCount(), allocations) << "Encode or Step allocated";
}

INSTANTIATE_TEST_SUITE_P(
    All, EveryEncoder,
    ::testing::Combine(::testing::ValuesIn(Names(PluginKind::kEncoder)),
                       ::testing::ValuesIn(Names(PluginKind::kEnv))));

// --- agents (over every environment) ---------------------------------------------------

using AgentEnv = std::tuple<std::string, std::string>;
class EveryAgent : public ::testing::TestWithParam<AgentEnv> {};

// Learning agents offer a "tiny" preset (a small network that starts
// learning within the first episode); the suite uses it when it exists.
TrialConfig MakeTrial(const std::string& agent, const std::string& env) {
  TrialConfig t;
  t.seed = 4;
  t.id = "conformance";
  t.env.plugin = env;
  t.agent.plugin = agent;
  for (const Preset& p : TheRegistry().Find(agent)->descriptor->presets) {
    if (p.name == "tiny") t.agent.params["preset"] = UserValue{std::string("tiny"), {}};
  }
  t.experiment.episodes = 3;
  return t;
}

// Twice the same, and the same again with a second thread for the agent
// (AgentContext::num_threads: results must not depend on it).
TEST_P(EveryAgent, RunsEpisodesDeterministically) {
  const auto& [agent_name, env_name] = GetParam();
  const ResolvedTrial trial = ResolveTrial(TheRegistry(), MakeTrial(agent_name, env_name));
  auto run = [&](int threads) {
    TrialObjects objects(TheRegistry(), trial, threads);
    std::string rows;
    std::vector<TrajectoryPoint> trajectory;
    for (int k = 0; k < 3; ++k) {
      const EpisodeStats s = RunEpisode(objects, k, static_cast<uint64_t>(k), &trajectory);
      EXPECT_EQ(s.agent_metrics.size(), objects.agent().MetricNames().size());
      for (const auto& p : trajectory) {
        EXPECT_GE(p.action, -1);
        EXPECT_LT(p.action, objects.env().spec().num_actions);
      }
      rows += EpisodesCsvRow(s);
    }
    return rows;
  };
  const std::string once = run(1);
  EXPECT_EQ(once, run(1));
  EXPECT_EQ(once, run(2));
}

bool Declares(const std::string& plugin, const std::string& param) {
  for (const ParamSpec& p : TheRegistry().Find(plugin)->descriptor->params) {
    if (p.name == param) return true;
  }
  return false;
}

TEST_P(EveryAgent, SaveAndLoadRoundTrip) {
  const auto& [agent_name, env_name] = GetParam();
  TrialConfig config = MakeTrial(agent_name, env_name);
  // greedy means no dropout masks, which the two agents would draw apart
  if (Declares(agent_name, "eval_dropout")) {
    config.agent.params["eval_dropout"] = UserValue{false, {}};
  }
  const ResolvedTrial trial = ResolveTrial(TheRegistry(), config);
  TrialObjects objects(TheRegistry(), trial);
  RunEpisode(objects, 0, 0, nullptr);
  const auto dir = std::filesystem::temp_directory_path() /
                   ("navlab_conformance_" + agent_name + "_" + env_name);
  std::filesystem::create_directories(dir);
  objects.agent().Save(dir);
  TrialObjects fresh(TheRegistry(), trial);
  EXPECT_NO_THROW(fresh.agent().Load(dir));
  std::filesystem::remove_all(dir);
  // greedy episodes of the saved and the loaded agent are identical, for
  // agents whose greedy policy is their saved values
  auto greedy = [](TrialObjects& o) {
    o.agent().SetMode(Agent::Mode::kEval);
    std::vector<TrajectoryPoint> trajectory;
    RunEpisode(o, 1, 7, &trajectory);
    std::vector<int> actions;
    for (const auto& p : trajectory) actions.push_back(p.action);
    return actions;
  };
  const std::vector<int> saved = greedy(objects);
  if (objects.agent().ActionValues().empty()) return;
  EXPECT_EQ(saved, greedy(fresh));
}

// --- every DQN agent (those declaring the shared training parameters) -----------

class EveryDqnAgent : public ::testing::TestWithParam<std::string> {};

// An agent is judged in the dropout mode it acted in: eval_dropout follows
// dropout_acting by default and under every preset.
TEST_P(EveryDqnAgent, IsEvaluatedWithTheDropoutItActsWith) {
  const PluginDescriptor& d = *TheRegistry().Find(GetParam())->descriptor;
  std::vector<std::string> presets = {"none"};
  for (const Preset& p : d.presets) presets.push_back(p.name);
  for (const std::string& preset : presets) {
    const ParamSet p =
        ResolveParams(d.name, d.params, d.presets, {{"preset", UserValue{preset, {}}}});
    EXPECT_EQ(p.GetBool("eval_dropout"), p.GetBool("dropout_acting")) << preset;
  }
}

// Episodic replay never trains on a window that crosses an episode start,
// so an acting window that does (the context kept across episodes) is
// refused before a trial runs.
TEST_P(EveryDqnAgent, RefusesActingWindowsThatNoTrainingWindowMatches) {
  TrialConfig t = MakeTrial(GetParam(), Names(PluginKind::kEnv).front());
  t.agent.params["replay"] = UserValue{std::string("episodic"), {}};
  t.agent.params["clear_context_on_reset"] = UserValue{false, {"f.toml", 9, 1}};
  try {
    const ResolvedTrial trial = ResolveTrial(TheRegistry(), t);
    TrialObjects objects(TheRegistry(), trial);
    FAIL() << "accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("clear_context_on_reset"), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("f.toml:9:1"), std::string::npos) << e.what();
  }
  t.agent.params["clear_context_on_reset"] = UserValue{true, {}};
  const ResolvedTrial trial = ResolveTrial(TheRegistry(), t);
  EXPECT_NO_THROW(TrialObjects(TheRegistry(), trial));
}

// Load checks the whole file before it changes a weight: a file refused for
// its last tensor (one NaN) leaves the agent as an untouched twin.
TEST_P(EveryDqnAgent, ARefusedModelFileLeavesTheAgentAsItWas) {
  TrialConfig config = MakeTrial(GetParam(), Names(PluginKind::kEnv).front());
  config.agent.params["eval_dropout"] = UserValue{false, {}};
  const ResolvedTrial trial = ResolveTrial(TheRegistry(), config);
  TrialObjects trained(TheRegistry(), trial);
  RunEpisode(trained, 0, 0, nullptr);
  const auto dir = std::filesystem::temp_directory_path() /
                   ("navlab_conformance_refused_" + GetParam());
  std::filesystem::create_directories(dir / "bad");
  trained.agent().Save(dir);
  const auto saved = safetensors::File::Read(dir / "model.safetensors");
  const std::vector<std::string> names = saved.Names();
  std::vector<std::vector<float>> values;
  std::vector<std::vector<int64_t>> shapes;
  for (const std::string& name : names) {
    values.emplace_back(saved.Data(name).begin(), saved.Data(name).end());
    shapes.emplace_back(saved.Shape(name).begin(), saved.Shape(name).end());
  }
  ASSERT_FALSE(values.back().empty());
  values.back().back() = std::numeric_limits<float>::quiet_NaN();
  std::vector<safetensors::TensorView> views;
  for (size_t i = 0; i < names.size(); ++i)
    views.push_back({names[i], shapes[i], values[i]});
  safetensors::Write(dir / "bad/model.safetensors", views, saved.metadata());

  TrialObjects untouched(TheRegistry(), trial), refused(TheRegistry(), trial);
  EXPECT_THROW(refused.agent().Load(dir / "bad"), UsageError);
  std::filesystem::remove_all(dir);
  auto greedy_values = [](TrialObjects& o) {
    o.agent().SetMode(Agent::Mode::kEval);
    std::vector<float> q;
    RunEpisode(o, 1, 7, nullptr, [&](const StepView& s) {
      q.insert(q.end(), s.action_values.begin(), s.action_values.end());
    });
    return q;
  };
  EXPECT_EQ(greedy_values(untouched), greedy_values(refused));
}

INSTANTIATE_TEST_SUITE_P(All, EveryDqnAgent, ::testing::ValuesIn([] {
                           std::vector<std::string> out;
                           for (const auto& n : Names(PluginKind::kAgent)) {
                             if (Declares(n, "dropout_acting") && Declares(n, "replay")) {
                               out.push_back(n);
                             }
                           }
                           return out;
                         }()));

INSTANTIATE_TEST_SUITE_P(
    All, EveryAgent,
    ::testing::Combine(::testing::ValuesIn(Names(PluginKind::kAgent)),
                       ::testing::ValuesIn(Names(PluginKind::kEnv))));

}  // namespace
}  // namespace navlab
