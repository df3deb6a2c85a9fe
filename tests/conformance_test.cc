// The conformance suite: every registered environment, encoder and agent
// plugin goes through the same checks (OpenSpiel basic_tests, dm_env's
// EnvironmentTestMixin, Gymnasium's env_checker). A new plugin is covered as
// soon as it is built into the plugin folder.
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "navlab/internals.h"
#include "navlab/random.h"
#include "navlab/safetensors.h"
#include "navlab/state.h"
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

bool Declares(const std::string& plugin, const std::string& param) {
  for (const ParamSpec& p : TheRegistry().Find(plugin)->descriptor->params) {
    if (p.name == param) return true;
  }
  return false;
}

// Whether `plugin` declares string parameter `param` with choice `choice`.
bool Offers(const std::string& plugin, const std::string& param, const std::string& choice) {
  for (const ParamSpec& p : TheRegistry().Find(plugin)->descriptor->params) {
    if (p.name == param) {
      return std::find(p.choices.begin(), p.choices.end(), choice) != p.choices.end();
    }
  }
  return false;
}

// A reader of what `writer` holds, as a resumed run gets it back.
StateReader ReaderOf(const StateWriter& writer, const std::string& source = "test state") {
  return StateReader(source, writer.entries());
}

// A folder of its own for one test (ctest runs tests in parallel).
std::filesystem::path TempDir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   fmt::format("navlab_conformance_{}_{}", name, ::getpid());
  std::filesystem::create_directories(dir);
  return dir;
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

// Resuming: an environment restored by LoadState into a fresh instance plays
// the following episodes exactly as the saved one does. An environment that
// offers start = "sequence" (the water mazes) uses it: its position in the
// release sequence runs across episodes.
TEST_P(EveryEnv, LoadStateContinuesAsTheSavedEnvironmentDoes) {
  const std::string& name = GetParam();
  const PluginDescriptor& d = *TheRegistry().Find(name)->descriptor;
  std::map<std::string, UserValue> user;
  const bool sequence = Offers(name, "start", "sequence");
  if (sequence) user["start"] = UserValue{std::string("sequence"), {}};
  const ParamSet params = ResolveParams(name, d.params, d.presets, user);
  auto make = [&] { return TheRegistry().MakeEnv(name, params, EnvContext{7}); };
  const int num_actions = make()->spec().num_actions;
  // episodes [first, last) with actions from `rng`: every observation,
  // reward, pose and flag
  auto play = [&](Environment& env, int first, int last, Rng& rng) {
    std::vector<double> trace;
    StepResult r;
    for (int k = first; k < last; ++k) {
      env.Reset(static_cast<uint64_t>(k), r);
      while (true) {
        trace.insert(trace.end(), r.observation.begin(), r.observation.end());
        trace.insert(trace.end(), {r.reward, r.info.x, r.info.y, r.info.heading,
                                   r.terminated ? 1.0 : 0.0, r.truncated ? 1.0 : 0.0});
        if (r.done() || trace.size() > 4000) break;
        env.Step(static_cast<int>(rng.UniformInt(static_cast<uint64_t>(num_actions))), r);
      }
    }
    return trace;
  };
  const auto saved = make();
  Rng rng(3);
  play(*saved, 0, 2, rng);
  StateWriter state;
  saved->SaveState(state);
  const auto resumed = make();
  resumed->LoadState(ReaderOf(state));
  Rng rng_resumed = rng;
  Rng rng_fresh = rng;
  const std::vector<double> expected = play(*saved, 2, 5, rng);
  EXPECT_EQ(play(*resumed, 2, 5, rng_resumed), expected);
  if (sequence) {
    // the check can fail: without the state, the sequence starts over
    EXPECT_NE(play(*make(), 2, 5, rng_fresh), expected);
  }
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

// Resuming: an encoder restored by LoadState into a fresh instance encodes
// the following episodes exactly as the saved one does.
TEST_P(EveryEncoder, LoadStateContinuesAsTheSavedEncoderDoes) {
  const auto& [encoder_name, env_name] = GetParam();
  const auto env = MakeEnv(env_name);
  EncoderContext context{env->spec().observation, &env->spec()};
  auto make = [&] {
    return TheRegistry().MakeEncoder(encoder_name, Defaults(encoder_name), context);
  };
  const size_t n = static_cast<size_t>(make()->output_spec().size());
  // episodes [first, last) of the environment, actions from `rng`
  auto encode = [&](ObservationEncoder& encoder, int first, int last, Rng& rng) {
    std::vector<float> out, encoded(n);
    StepResult r;
    for (int k = first; k < last; ++k) {
      env->Reset(static_cast<uint64_t>(k), r);
      encoder.Reset();
      int previous = -1;
      for (int t = 0; t < 60 && !r.done(); ++t) {
        encoder.Encode(r.observation, previous, encoded);
        out.insert(out.end(), encoded.begin(), encoded.end());
        previous = static_cast<int>(rng.UniformInt(static_cast<uint64_t>(env->spec().num_actions)));
        env->Step(previous, r);
      }
    }
    return out;
  };
  const auto saved = make();
  Rng rng(8);
  encode(*saved, 0, 2, rng);
  StateWriter state;
  saved->SaveState(state);
  const auto resumed = make();
  resumed->LoadState(ReaderOf(state));
  Rng again = rng;
  const std::vector<float> expected = encode(*saved, 2, 4, rng);
  EXPECT_EQ(encode(*resumed, 2, 4, again), expected);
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

// Introspection (navlab/internals.h): with a recorder, every greedy Act
// reports exactly the kinds the plugin declares (PluginDescriptor::records):
// attention once per layer and head, each a softmax over one context's keys;
// a hidden state once, of a constant size; nothing for an agent declaring
// neither. And recording changes nothing: the same actions, action values
// and episodes.csv row as without a recorder.
TEST_P(EveryAgent, RecordsWhatItDeclaresAndChangesNothing) {
  const auto& [agent_name, env_name] = GetParam();
  const InternalsKinds declared =
      TheRegistry().Find(agent_name)->descriptor->records;
  const ResolvedTrial trial =
      ResolveTrial(TheRegistry(), MakeTrial(agent_name, env_name));
  struct Sink : InternalsRecorder {
    std::vector<std::pair<int, int>> heads;
    std::vector<size_t> keys;
    std::vector<double> sums;
    double min_weight = 1.0;
    std::vector<size_t> hidden;
    void OnAttention(int layer, int head, std::span<const float> w) override {
      heads.emplace_back(layer, head);
      keys.push_back(w.size());
      double sum = 0.0;
      for (float x : w) {
        sum += x;
        min_weight = std::min(min_weight, static_cast<double>(x));
      }
      sums.push_back(sum);
    }
    void OnHidden(std::span<const float> state) override {
      hidden.push_back(state.size());
    }
    void Clear() {
      heads.clear();
      keys.clear();
      sums.clear();
      min_weight = 1.0;
      hidden.clear();
    }
  } sink;
  auto play = [&](InternalsRecorder* recorder) {
    TrialObjects objects(TheRegistry(), trial);
    objects.agent().SetMode(Agent::Mode::kEval);
    objects.agent().SetRecorder(recorder);
    std::string out;
    size_t hidden_size = 0;
    const StepCallback on_step = [&](const StepView& s) {
      out += fmt::format("{} {}\n", s.action, fmt::join(s.action_values, " "));
      if (recorder == nullptr) return;
      SCOPED_TRACE(fmt::format("step {}", s.step));
      if (declared.attention) {
        EXPECT_FALSE(sink.heads.empty());
        std::vector<std::pair<int, int>> sorted = sink.heads;
        std::sort(sorted.begin(), sorted.end());
        EXPECT_EQ(std::adjacent_find(sorted.begin(), sorted.end()),
                  sorted.end())
            << "a layer and head reported twice";
        for (size_t i = 0; i < sink.keys.size(); ++i) {
          EXPECT_EQ(sink.keys[i], sink.keys[0]) << "one context per step";
          EXPECT_NEAR(sink.sums[i], 1.0, 1e-5);
        }
        EXPECT_GE(sink.min_weight, 0.0);
      } else {
        EXPECT_TRUE(sink.heads.empty()) << "attention reported, not declared";
      }
      if (declared.hidden) {
        ASSERT_EQ(sink.hidden.size(), 1u);
        if (hidden_size == 0) hidden_size = sink.hidden[0];
        EXPECT_GT(sink.hidden[0], 0u);
        EXPECT_EQ(sink.hidden[0], hidden_size);
      } else {
        EXPECT_TRUE(sink.hidden.empty())
            << "a hidden state reported, not declared";
      }
      sink.Clear();
    };
    for (int k = 0; k < 2; ++k) {
      out += EpisodesCsvRow(
          RunEpisode(objects, k, static_cast<uint64_t>(k), nullptr, on_step));
    }
    objects.agent().SetRecorder(nullptr);
    return out;
  };
  const std::string plain = play(nullptr);
  EXPECT_EQ(play(&sink), plain);
}

// --- resuming a trial: SaveState / LoadState ------------------------------------

// What an episode produced, bit for bit: its episodes.csv row (agent metrics
// included) and every action with the action values behind it.
struct EpisodeRecord {
  std::string row;
  std::vector<int> actions;
  std::vector<uint32_t> values;
  bool operator==(const EpisodeRecord&) const = default;
};

// One trial driven as the runner drives it (RunTrial): BeginPhase when a
// phase starts, RunEpisode with the runner's reset seeds; and saved and
// resumed as the runner does: the agent into section "agent" and the
// environment of every phase N into "env.N" of a StateFile at an episode
// boundary; on resume, objects built afresh, BeginPhase for the phase of the
// last saved episode, then LoadState.
class TrialRun {
 public:
  TrialRun(const ResolvedTrial& trial, int threads)
      : trial_(trial), objects_(TheRegistry(), trial, threads) {}

  void Start() { BeginPhase(objects_, trial_, 0, nullptr); }

  // Continues after a save made when episodes [0, next) were done.
  void Resume(const StateFile& file, int next) {
    phase_ = PhaseOf(next - 1);
    BeginPhase(objects_, trial_, phase_, phase_ > 0 ? &trial_.phases[phase_ - 1] : nullptr);
    objects_.agent().LoadState(file.Reader("agent"));
    for (size_t k = 0; k < trial_.phases.size(); ++k) {
      objects_.SetPhase(k);
      objects_.env().LoadState(file.Reader(fmt::format("env.{}", k)));
    }
    objects_.SetPhase(phase_);
  }

  EpisodeRecord Episode(int k) {
    while (phase_ + 1 < trial_.phases.size() && k >= trial_.phases[phase_ + 1].first_episode) {
      ++phase_;
      BeginPhase(objects_, trial_, phase_, &trial_.phases[phase_ - 1]);
    }
    EpisodeRecord record;
    const EpisodeStats stats = RunEpisode(
        objects_, k, DeriveSeed(trial_.config.seed, "env.episode", static_cast<uint64_t>(k)),
        nullptr, [&](const StepView& step) {
          record.actions.push_back(step.action);
          for (float v : step.action_values) record.values.push_back(std::bit_cast<uint32_t>(v));
        });
    record.row = EpisodesCsvRow(stats);
    stats_.push_back(stats);
    return record;
  }

  StateFile Save() {
    StateFile file;
    objects_.agent().SaveState(file.Section("agent"));
    for (size_t k = 0; k < trial_.phases.size(); ++k) {
      objects_.SetPhase(k);
      objects_.env().SaveState(file.Section(fmt::format("env.{}", k)));
    }
    objects_.SetPhase(phase_);
    return file;
  }

  // The agent's state entries now, for comparing whole states.
  std::vector<StateWriter::Entry> AgentState() {
    StateWriter w;
    objects_.agent().SaveState(w);
    return w.entries();
  }

  // What Agent::Save writes (model.safetensors), or "" for an agent that
  // saves nothing.
  std::string Model(const std::filesystem::path& dir) {
    std::filesystem::create_directories(dir);
    objects_.agent().Save(dir);
    std::ifstream in(dir / "model.safetensors", std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }

  Agent& agent() { return objects_.agent(); }
  const std::vector<EpisodeStats>& stats() const { return stats_; }

 private:
  size_t PhaseOf(int episode) const {
    size_t p = 0;
    while (p + 1 < trial_.phases.size() && episode >= trial_.phases[p + 1].first_episode) ++p;
    return p;
  }

  const ResolvedTrial& trial_;
  TrialObjects objects_;
  size_t phase_ = 0;
  std::vector<EpisodeStats> stats_;
};

// The first entry in which two states differ, "" if none.
std::string FirstDifference(const std::vector<StateWriter::Entry>& a,
                            const std::vector<StateWriter::Entry>& b) {
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    if (a[i].name != b[i].name || a[i].bytes != b[i].bytes) return a[i].name;
  }
  return a.size() == b.size() ? "" : "(the entry count)";
}

using ResumePoints = std::function<std::vector<int>(const std::vector<EpisodeStats>&)>;

// Runs `episodes` episodes of `trial`, saving after every episode; then,
// for every k that `resume_at` picks from the episodes, resumes the state
// saved after episode k - 1 in fresh objects and runs the rest (the last k
// also with two agent threads when `two_threads`): every episode, action,
// action value and metric, the final model file and the final agent state
// must be those of the run that never stopped. Returns that run's episodes.
std::vector<EpisodeStats> ExpectResumesBitForBit(const ResolvedTrial& trial, int episodes,
                                                 const ResumePoints& resume_at,
                                                 const std::string& name,
                                                 bool two_threads = false) {
  const std::filesystem::path dir = TempDir(name);
  TrialRun reference(trial, 1);
  reference.Start();
  std::vector<EpisodeRecord> records;
  std::vector<StateFile> saved;  // saved[k]: after episodes [0, k)
  saved.emplace_back();
  for (int k = 0; k < episodes; ++k) {
    records.push_back(reference.Episode(k));
    saved.push_back(reference.Save());
  }
  const std::string model = reference.Model(dir / "reference");
  const auto final_state = reference.AgentState();
  std::vector<std::pair<int, int>> runs;  // (k, threads)
  for (const int k : resume_at(reference.stats())) runs.emplace_back(k, 1);
  EXPECT_FALSE(runs.empty());
  if (two_threads && !runs.empty()) runs.emplace_back(runs.back().first, 2);
  for (const auto& [k, threads] : runs) {
    SCOPED_TRACE(fmt::format("resumed after episode {} with {} thread(s)", k - 1, threads));
    if (k <= 0 || k >= episodes) {
      ADD_FAILURE() << "no episode boundary " << k;
      continue;
    }
    // through the file, as a resumed run reads it
    const std::filesystem::path path = dir / fmt::format("state_{}_{}", k, threads);
    saved[static_cast<size_t>(k)].Save(path);
    TrialRun resumed(trial, threads);
    resumed.Resume(StateFile::Load(path), k);
    for (int e = k; e < episodes; ++e) {
      const EpisodeRecord r = resumed.Episode(e);
      EXPECT_EQ(r.row, records[static_cast<size_t>(e)].row) << "episode " << e;
      EXPECT_TRUE(r == records[static_cast<size_t>(e)]) << "episode " << e;
    }
    EXPECT_TRUE(resumed.Model(dir / fmt::format("resumed_{}_{}", k, threads)) == model)
        << "Save() wrote other bytes";
    EXPECT_EQ(FirstDifference(resumed.AgentState(), final_state), "")
        << "the final agent state differs";
  }
  std::filesystem::remove_all(dir);
  return reference.stats();
}

// Every agent over every environment, with the suite's usual trial (the
// tiny preset where there is one): saved after the first episode.
TEST_P(EveryAgent, ResumesBitForBit) {
  const auto& [agent_name, env_name] = GetParam();
  TrialConfig config = MakeTrial(agent_name, env_name);
  const ResolvedTrial trial = ResolveTrial(TheRegistry(), config);
  {
    TrialObjects probe(TheRegistry(), trial);
    StateWriter w;
    try {
      probe.agent().SaveState(w);
    } catch (const NotResumableError& e) {
      GTEST_SKIP() << agent_name << " is not resumable (its trials rerun from the start): "
                   << e.what();
    }
  }
  ExpectResumesBitForBit(trial, 3, [](const auto&) { return std::vector<int>{1}; },
                         agent_name + "_" + env_name);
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

// A trial for the resume checks of a DQN agent: a water maze (an
// environment offering start = "sequence") with short episodes and its
// release sequence running over them; the agent's tiny preset learning
// within a few episodes, dropout everywhere.
TrialConfig DqnResumeTrial(const std::string& agent) {
  std::string env = Names(PluginKind::kEnv).front();
  for (const std::string& e : Names(PluginKind::kEnv)) {
    if (Offers(e, "start", "sequence") && Declares(e, "max_steps")) {
      env = e;
      break;
    }
  }
  TrialConfig t = MakeTrial(agent, env);
  if (Offers(env, "start", "sequence")) {
    t.env.params["start"] = UserValue{std::string("sequence"), {}};
  }
  if (Declares(env, "max_steps")) t.env.params["max_steps"] = UserValue{int64_t{40}, {}};
  auto set = [&](const char* key, ParamValue v) {
    t.agent.params[key] = UserValue{std::move(v), {}};
  };
  set("min_replay", int64_t{60});
  set("train_every", int64_t{2});
  set("target_update_every", int64_t{50});
  set("dropout_acting", true);
  set("dropout_target", true);
  set("eval_dropout", true);
  if (Declares(agent, "dropout")) set("dropout", 0.1);
  return t;
}

// Counted environment steps (past the pre-fill) after each episode of a
// trial in training mode, as DqnAgent counts them: step i of the trial (from
// 0) counts when the replay holds more than min_replay transitions.
std::vector<int64_t> CountedSteps(const std::vector<EpisodeStats>& stats, int64_t min_replay) {
  std::vector<int64_t> out;
  int64_t total = 0;
  for (const EpisodeStats& s : stats) {
    total += s.steps;
    out.push_back(std::max<int64_t>(0, total - (min_replay + 1)));
  }
  return out;
}

// In training mode, over flat replay with the context kept across episodes
// and over episodic replay with double DQN and clipping: saved before the
// replay's pre-fill ends, after it but before the first target update, and
// after that, with epsilon mid-schedule all along; the last resumed with a
// second agent thread (the bits must not depend on it).
TEST_P(EveryDqnAgent, ResumesBitForBitAcrossTheTrainingSchedule) {
  const std::string& agent = GetParam();
  for (const bool episodic : {false, true}) {
    SCOPED_TRACE(episodic ? "episodic replay" : "flat replay");
    TrialConfig config = DqnResumeTrial(agent);
    config.experiment.episodes = 9;
    auto set = [&](const char* key, ParamValue v) {
      config.agent.params[key] = UserValue{std::move(v), {}};
    };
    set("replay", std::string(episodic ? "episodic" : "flat"));
    set("clear_context_on_reset", episodic);
    set("double_dqn", episodic);
    set("max_grad_norm", episodic ? 1.0 : 0.0);
    const ResolvedTrial trial = ResolveTrial(TheRegistry(), config);
    const int64_t min_replay = trial.agent.params.GetInt("min_replay");
    const int64_t target_every = trial.agent.params.GetInt("target_update_every");
    const auto stats = ExpectResumesBitForBit(
        trial, 9,
        [&](const std::vector<EpisodeStats>& s) {
          const std::vector<int64_t> counted = CountedSteps(s, min_replay);
          std::vector<int> at;
          // before: nothing counted yet
          if (counted[0] == 0) at.push_back(1);
          // between the pre-fill's end and the first target update
          for (size_t k = 0; k + 2 < s.size(); ++k) {
            if (counted[k] > 0 && counted[k] <= target_every) {
              at.push_back(static_cast<int>(k) + 1);
              break;
            }
          }
          // past the first target update, a few episodes before the end
          for (size_t k = 0; k + 2 < s.size(); ++k) {
            if (counted[k] > target_every + 10) {
              at.push_back(static_cast<int>(k) + 1);
              break;
            }
          }
          EXPECT_EQ(at.size(), 3u) << "the trial misses a save point; its counted steps: "
                                   << ::testing::PrintToString(counted);
          return at;
        },
        fmt::format("{}_schedule_{}", agent, episodic ? "episodic" : "flat"),
        /*two_threads=*/true);
    // learning all along, and the schedule mid-way at the end: epsilon still
    // well above where it decays to
    const std::vector<std::string> metrics = TrialObjects(TheRegistry(), trial).metric_names();
    const auto column = [&](const char* metric) {
      return static_cast<size_t>(std::find(metrics.begin(), metrics.end(), metric) -
                                 metrics.begin());
    };
    ASSERT_LT(column("updates"), metrics.size());
    ASSERT_LT(column("epsilon"), metrics.size());
    double updates = 0.0;
    for (const EpisodeStats& e : stats) updates += e.agent_metrics[column("updates")];
    EXPECT_GT(updates, 20.0);
    EXPECT_GT(stats.back().agent_metrics[column("epsilon")],
              trial.agent.params.GetFloat("epsilon_end") + 0.1);
  }
}

// A protocol with a probe: training; a frozen phase with another exploration
// rate and without the platform; training again at that rate (so resuming
// there, BeginPhase has no new value to hand over: the rate in force comes
// from the state). The acting context runs across episodes and phases.
// Saved at the end of the first phase (the probe begins after the resume),
// inside the probe, at its end, and inside the last phase.
TEST_P(EveryDqnAgent, ResumesBitForBitAroundAFrozenPhase) {
  const std::string& agent = GetParam();
  TrialConfig config = DqnResumeTrial(agent);
  config.agent.params["clear_context_on_reset"] = UserValue{false, {}};
  PhaseConfig train, probe, again;
  train.name = "train";
  train.episodes = 3;
  probe.name = "probe";
  probe.episodes = 2;
  probe.learn = false;
  for (PhaseConfig* p : {&probe, &again}) {
    p->agent["epsilon_end"] = UserValue{0.3, {}};
    p->agent["epsilon_start"] = UserValue{0.3, {}};
  }
  if (Declares(config.env.plugin, "platform_present")) {
    probe.env["platform_present"] = UserValue{false, {}};
  }
  again.name = "again";
  again.episodes = 3;
  config.phases = {train, probe, again};
  config.experiment.episodes = 8;
  const ResolvedTrial trial = ResolveTrial(TheRegistry(), config);
  const auto stats = ExpectResumesBitForBit(
      trial, 8, [](const auto&) { return std::vector<int>{3, 4, 5, 6}; },
      agent + "_frozen");
  // frozen episodes made no update; the others did
  const std::vector<std::string> metrics = TrialObjects(TheRegistry(), trial).metric_names();
  const size_t updates = static_cast<size_t>(
      std::find(metrics.begin(), metrics.end(), "updates") - metrics.begin());
  ASSERT_LT(updates, metrics.size());
  EXPECT_EQ(stats[3].agent_metrics[updates] + stats[4].agent_metrics[updates], 0.0);
  EXPECT_GT(stats[5].agent_metrics[updates] + stats[6].agent_metrics[updates], 0.0);
}

// A state saved with other training parameters (here a longer context) is
// refused with an error naming the state and the parameter.
TEST_P(EveryDqnAgent, LoadStateRefusesAStateOfOtherTrainingParameters) {
  const std::string& agent = GetParam();
  TrialConfig config = DqnResumeTrial(agent);
  const ResolvedTrial trial = ResolveTrial(TheRegistry(), config);
  TrialObjects saved(TheRegistry(), trial);
  BeginPhase(saved, trial, 0, nullptr);
  RunEpisode(saved, 0, 0, nullptr);
  StateWriter state;
  saved.agent().SaveState(state);
  config.agent.params["context_length"] =
      UserValue{trial.agent.params.GetInt("context_length") + 1, {}};
  const ResolvedTrial other = ResolveTrial(TheRegistry(), config);
  TrialObjects fresh(TheRegistry(), other);
  try {
    fresh.agent().LoadState(ReaderOf(state, "state.bin agent"));
    FAIL() << "accepted";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("state.bin agent"), std::string::npos) << what;
    EXPECT_NE(what.find("context_length"), std::string::npos) << what;
    EXPECT_NE(what.find("hint:"), std::string::npos) << what;
  }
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
