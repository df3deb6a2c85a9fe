#include "framestack_dqn.h"

#include <gtest/gtest.h>
#include <malloc.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <ostream>
#include <set>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "navlab/error.h"
#include "navlab/params.h"
#include "testing/agent_testing.h"
#include "testing/allocation_counter.h"
#include "testing/dqn_agent_tests.h"
#include "testing/gradient_check.h"

namespace navlab::framestack_dqn {
namespace {

using test_support::MatrixD;
using test_support::ParameterGradientError;
using test_support::RandomMatrix;

ModelConfig Small() {
  ModelConfig c;
  c.obs_dim = 3;
  c.num_actions = 3;
  c.stack = 3;
  c.hidden = {7, 5};
  c.init_std = 0.5;  // large enough that every path carries gradient
  return c;
}

struct Variant {
  const char* name;
  std::vector<int> hidden;
  bool gelu;
  double dropout;
  int stack;
};

void PrintTo(const Variant& v, std::ostream* os) { *os << v.name; }

class ModelGradientTest : public ::testing::TestWithParam<Variant> {};

// The whole network, end to end, against finite differences in double.
TEST_P(ModelGradientTest, MatchesFiniteDifferences) {
  const Variant v = GetParam();
  ModelConfig c = Small();
  c.hidden = v.hidden;
  c.gelu = v.gelu;
  c.dropout = v.dropout;
  c.stack = v.stack;
  Model<double> model(c);
  Rng rng(1);
  model.Init(rng);
  nn::ParameterList<double> params = model.Parameters();
  // non-zero biases, so that their gradients are checked at a generic point
  for (nn::Parameter<double>* p : params) {
    if (p->shape.size() == 1)
      p->value = RandomMatrix(1, p->value.cols(), rng, 0.1);
  }
  const int batch = 2,
            length = 5;  // longer than the stack: padded and full stacks
  MatrixD obs = RandomMatrix(batch * length, c.obs_dim, rng);
  MatrixD r = RandomMatrix(batch * length, c.num_actions, rng);
  MatrixD q(batch * length, c.num_actions);
  auto loss = [&] {
    Rng fixed(7);  // the same dropout masks at every evaluation
    model.Forward(obs, batch, length, v.dropout > 0, fixed, q);
    return (q.array() * r.array()).sum();
  };
  nn::ZeroGrad(params);
  loss();
  model.Backward(r);
  std::string worst;
  EXPECT_LT(ParameterGradientError(params, loss, &worst), 1e-6) << worst;
  // gradients accumulate: a second Backward doubles them
  const MatrixD first = params[0]->grad;
  loss();
  model.Backward(r);
  EXPECT_LT((params[0]->grad - 2.0 * first).norm(),
            1e-12 * (1.0 + first.norm()));
}

INSTANTIATE_TEST_SUITE_P(
    Variants, ModelGradientTest,
    ::testing::Values(Variant{"relu", {7, 5}, false, 0.0, 3},
                      Variant{"relu_dropout", {7, 5}, false, 0.3, 3},
                      Variant{"gelu", {7, 5}, true, 0.0, 3},
                      Variant{"gelu_dropout", {7, 5}, true, 0.4, 3},
                      Variant{"one_hidden", {6}, true, 0.2, 2},
                      Variant{"three_hidden", {6, 4, 5}, false, 0.2, 4},
                      Variant{"linear", {}, false, 0.0, 3},
                      Variant{"stack1", {7, 5}, true, 0.0, 1}),
    [](const auto& test) { return std::string(test.param.name); });

TEST(ModelTest, StacksTheLastObservationsNewestLastWithZerosBeforeTheStart) {
  ModelConfig c;
  c.obs_dim = 2;
  c.num_actions = 2;
  c.stack = 3;
  c.hidden = {4};
  Model<double> model(c);
  Rng rng(1);
  model.Init(rng);
  const int batch = 2, length = 4;
  // o(b, t) = [10 b + t + 1, -(10 b + t + 1)]
  MatrixD obs(batch * length, 2);
  for (int b = 0; b < batch; ++b) {
    for (int t = 0; t < length; ++t) {
      obs(b * length + t, 0) = 10 * b + t + 1;
      obs(b * length + t, 1) = -(10 * b + t + 1);
    }
  }
  MatrixD q(batch * length, 2);
  model.Forward(obs, batch, length, false, rng, q);
  const MatrixD s = model.stacked_input();
  ASSERT_EQ(s.rows(), 8);
  ASSERT_EQ(s.cols(), 6);
  MatrixD expected(8, 6);
  expected << 0, 0, 0, 0, 1, -1,  //
      0, 0, 1, -1, 2, -2,         //
      1, -1, 2, -2, 3, -3,        //
      2, -2, 3, -3, 4, -4,        //
      0, 0, 0, 0, 11, -11,        // sequence 1 starts afresh
      0, 0, 11, -11, 12, -12,     //
      11, -11, 12, -12, 13, -13,  //
      12, -12, 13, -13, 14, -14;
  EXPECT_EQ(s, expected);
}

// Changing observation s of a sequence changes exactly positions s..s+k-1 of
// that sequence; every other Q-value stays the same bit for bit.
TEST(ModelTest, PositionsSeeOnlyTheLastStackObservationsOfTheirOwnWindow) {
  for (int k : {1, 3, 5}) {
    ModelConfig c = Small();
    c.stack = k;
    c.init_std = 0.3;
    Model<float> model(c);
    Rng rng(2);
    model.Init(rng);
    const int batch = 2, length = 8;
    nn::Matrix<float> obs =
        nn::Matrix<float>::Random(batch * length, c.obs_dim);
    nn::Matrix<float> q0(batch * length, 3), q1(batch * length, 3);
    model.Forward(obs, batch, length, false, rng, q0);
    for (int s = 0; s < length; ++s) {
      nn::Matrix<float> changed = obs;
      changed.row(s).array() += 3.0f;  // sequence 0, position s
      model.Forward(changed, batch, length, false, rng, q1);
      for (int t = 0; t < length; ++t) {
        if (t >= s && t < s + k) {
          EXPECT_NE(q0.row(t), q1.row(t))
              << "k " << k << " s " << s << " t " << t;
        } else {
          EXPECT_EQ(q0.row(t), q1.row(t))
              << "k " << k << " s " << s << " t " << t;
        }
      }
      EXPECT_EQ(q0.bottomRows(length), q1.bottomRows(length)) << "sequence 1";
    }
  }
}

TEST(ModelTest, ParameterNamesAndShapesFollowPyTorchSequential) {
  ModelConfig c;  // the defaults: 24 inputs, 4 actions, stack 4, [256, 256]
  Model<float> model(c);
  std::vector<std::string> names;
  std::map<std::string, std::vector<int64_t>> shapes;
  int64_t count = 0;
  for (const auto* p : model.Parameters()) {
    names.push_back(p->name);
    shapes[p->name] = p->shape;
    count += p->size();
  }
  EXPECT_EQ(names, (std::vector<std::string>{"mlp.0.weight", "mlp.0.bias",
                                             "mlp.2.weight", "mlp.2.bias",
                                             "mlp.4.weight", "mlp.4.bias"}));
  EXPECT_EQ(shapes["mlp.0.weight"], (std::vector<int64_t>{256, 96}));
  EXPECT_EQ(shapes["mlp.0.bias"], (std::vector<int64_t>{256}));
  EXPECT_EQ(shapes["mlp.2.weight"], (std::vector<int64_t>{256, 256}));
  EXPECT_EQ(shapes["mlp.4.weight"], (std::vector<int64_t>{4, 256}));
  EXPECT_EQ(shapes["mlp.4.bias"], (std::vector<int64_t>{4}));
  EXPECT_EQ(count, 96 * 256 + 256 + 256 * 256 + 256 + 256 * 4 + 4);

  c.hidden = {};
  c.stack = 2;
  Model<float> linear(c);
  const auto params = linear.Parameters();
  ASSERT_EQ(params.size(), 2u);
  EXPECT_EQ(params[0]->name, "mlp.0.weight");
  EXPECT_EQ(params[0]->shape, (std::vector<int64_t>{4, 48}));
}

TEST(ModelTest, InitIsNormalWithZeroBiases) {
  ModelConfig c;
  Model<double> model(c);
  Rng rng(3);
  model.Init(rng);
  for (const auto* p : model.Parameters()) {
    if (p->shape.size() == 1) {
      EXPECT_EQ(p->value.norm(), 0.0) << p->name;
    } else {
      const double n = static_cast<double>(p->value.size());
      const double mean = p->value.sum() / n;
      const double std = std::sqrt(p->value.squaredNorm() / n - mean * mean);
      EXPECT_NEAR(mean, 0.0, 5 * 0.02 / std::sqrt(n)) << p->name;
      EXPECT_NEAR(std, 0.02, 0.02 * 0.1) << p->name;
    }
  }
}

TEST(NetworkTest, ActEqualsTheLastRowOfAForwardOverTheWindow) {
  ModelConfig c = Small();
  c.stack = 4;
  c.init_std = 0.3;
  FramestackNetwork net(c);
  Rng rng(4);
  net.model().Init(rng);
  for (int rows : {1, 3, 4, 10}) {
    nn::Matrix<float> window = nn::Matrix<float>::Random(rows, c.obs_dim);
    std::vector<float> q(3);
    net.Act(window, false, rng, q);
    nn::Matrix<float> full(rows, 3);
    net.Forward(window, 1, rows, false, rng, full);
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(q[static_cast<size_t>(a)], full(rows - 1, a), 1e-6f) << rows;
    }
    // before the start of the window is the same as zero observations
    if (rows < c.stack) {
      nn::Matrix<float> padded = nn::Matrix<float>::Zero(c.stack, c.obs_dim);
      padded.bottomRows(rows) = window;
      std::vector<float> qp(3);
      net.Act(padded, false, rng, qp);
      for (int a = 0; a < 3; ++a) {
        EXPECT_NEAR(q[static_cast<size_t>(a)], qp[static_cast<size_t>(a)],
                    1e-6f)
            << rows;
      }
    }
  }
}

// Once warmed up, a training Forward + Backward and acting calls of other
// sizes allocate nothing. AllocationCount sees operator new only; Eigen's
// buffers come from malloc, so the bytes malloc holds are compared as well
// (that catches a buffer that grows; it reads 0 under sanitizers).
TEST(NetworkTest, NoAllocationOnceWarmedUp) {
  ModelConfig c;
  c.obs_dim = 24;
  c.num_actions = 4;
  c.hidden = {64, 32};
  c.dropout = 0.2;
  c.gelu = true;
  FramestackNetwork net(c);
  Rng rng(5);
  net.model().Init(rng);
  const int batch = 8, length = 12;
  nn::Matrix<float> obs = nn::Matrix<float>::Random(batch * length, 24);
  nn::Matrix<float> q(batch * length, 4),
      dq = nn::Matrix<float>::Random(batch * length, 4);
  nn::Matrix<float> window = nn::Matrix<float>::Random(length, 24);
  const nn::ParameterList<float> params = net.Parameters();
  std::vector<float> qa(4);
  auto step = [&] {
    net.Forward(obs, batch, length, true, rng, q);  // the target's pass
    net.Forward(obs, batch, length, true, rng, q);
    nn::ZeroGrad(params);
    net.Backward(dq);
    for (int rows : {1, 2, 12}) net.Act(window.topRows(rows), true, rng, qa);
  };
  step();
  const long before = test_support::AllocationCount();
  const struct mallinfo2 heap_before = mallinfo2();
  step();
  step();
  const struct mallinfo2 heap_after = mallinfo2();
  EXPECT_EQ(test_support::AllocationCount(), before);
  EXPECT_EQ(heap_after.uordblks + heap_after.hblkhd,
            heap_before.uordblks + heap_before.hblkhd);
}

// --- the agent ------------------------------------------------------------

EnvSpec Spec() { return test_support::FakeEnvSpec(); }

std::map<std::string, UserValue> SmallAgent() {
  return {{"hidden", {std::vector<int64_t>{32, 32}, {}}},
          {"context_length", {int64_t{8}, {}}},
          {"batch_size", {int64_t{4}, {}}},
          {"min_replay", {int64_t{20}, {}}},
          {"train_every", {int64_t{2}, {}}},
          {"target_update_every", {int64_t{15}, {}}},
          {"lr", {1e-3, {}}}};
}

std::unique_ptr<Agent> MakeAgent(
    const EnvSpec& env, std::map<std::string, UserValue> user = SmallAgent(),
    uint64_t seed = 3) {
  return test_support::MakeAgentFrom(Describe(), env, user, seed);
}

void Play(Agent& agent, int steps, uint64_t world_seed = 5) {
  test_support::PlayFakeWorld(agent, steps, {.seed = world_seed});
}

using test_support::GreedyQ;

using test_support::RandomInputs;

TEST(FramestackAgentTest, TrainsAndIsDeterministic) {
  const EnvSpec env = Spec();
  auto with_dropout = SmallAgent();
  with_dropout["dropout"] = {0.3, {}};
  with_dropout["activation"] = {std::string("gelu"), {}};
  for (const auto& user : {SmallAgent(), with_dropout}) {
    auto a = MakeAgent(env, user), b = MakeAgent(env, user),
         c = MakeAgent(env, user, 4);
    auto& da = dynamic_cast<rl::DqnAgent&>(*a);
    const std::vector<std::vector<float>> probe(5,
                                                std::vector<float>(6, 0.25f));
    const auto untrained = GreedyQ(*MakeAgent(env, user), probe);
    Play(*a, 200);
    Play(*b, 200);
    Play(*c, 200);
    EXPECT_GT(da.updates(), 50);
    const auto qa = GreedyQ(*a, probe), qb = GreedyQ(*b, probe),
               qc = GreedyQ(*c, probe);
    EXPECT_EQ(qa, qb);         // same seed: bit for bit
    EXPECT_NE(qa, qc);         // another seed: another network
    EXPECT_NE(qa, untrained);  // it learned something
  }
}

// Acting through the agent's sliding window: Q at step i depends on the
// inputs i-stack+1..i only.
TEST(FramestackAgentTest, ActingSeesOnlyTheLastStackObservations) {
  const EnvSpec env = Spec();
  auto user = SmallAgent();  // stack 4, context_length 8
  user["clear_context_on_reset"] = {true, {}};
  auto agent = MakeAgent(env, user);
  Play(*agent, 60);
  auto inputs = RandomInputs(12, 6);
  auto changed = inputs;
  for (int i = 0; i < 3; ++i) changed[static_cast<size_t>(i)][0] += 1.0f;
  const auto q0 = GreedyQ(*agent, inputs), q1 = GreedyQ(*agent, changed);
  ASSERT_EQ(q0.size(), 12u * 4u);
  for (size_t i = 0; i < 12; ++i) {
    const std::vector<float> a(q0.begin() + 4 * i, q0.begin() + 4 * i + 4);
    const std::vector<float> b(q1.begin() + 4 * i, q1.begin() + 4 * i + 4);
    if (i <= 5) {
      EXPECT_NE(a, b) << i;  // a changed input is among the last 4
    } else {
      EXPECT_EQ(a, b) << i;
    }
  }
}

TEST(FramestackAgentTest, SaveLoadGivesIdenticalQValues) {
  // the acting window must start empty in both agents
  const EnvSpec env = Spec();
  auto user = SmallAgent();
  user["clear_context_on_reset"] = {true, {}};
  auto a = MakeAgent(env, user);
  Play(*a, 150);
  const auto dir =
      std::filesystem::temp_directory_path() / "framestack_dqn_test_checkpoint";
  std::filesystem::create_directories(dir);
  a->Save(dir);
  EXPECT_TRUE(std::filesystem::exists(dir / "model.safetensors"));
  auto b = MakeAgent(env, user, 99);  // other initial weights
  const auto probe = RandomInputs(10, 8);
  EXPECT_NE(GreedyQ(*a, probe), GreedyQ(*b, probe));
  b->Load(dir);
  EXPECT_EQ(GreedyQ(*a, probe), GreedyQ(*b, probe));
  // a checkpoint of another shape is refused with the tensor's name
  for (const auto& [key, value] : std::map<std::string, ParamValue>{
           {"hidden", std::vector<int64_t>{64, 32}}, {"stack", int64_t{3}}}) {
    auto other = user;
    other[key] = {value, {}};
    auto wrong = MakeAgent(env, other);
    try {
      wrong->Load(dir);
      ADD_FAILURE() << "expected an error for " << key;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("mlp.0.weight"), std::string::npos)
          << e.what();
    }
  }
  std::filesystem::remove_all(dir);
}

// --- parameters -------------------------------------------------------------

ParamSet Resolve(std::map<std::string, UserValue> user) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

TEST(FramestackParamsTest, DefaultsAndTheSameTrainingParametersAsDtqn) {
  const ParamSet p = Resolve({});
  EXPECT_EQ(p.GetInt("stack"), 4);
  EXPECT_EQ(p.GetIntArray("hidden"), (std::vector<int64_t>{256, 256}));
  EXPECT_EQ(p.GetString("activation"), "relu");
  EXPECT_EQ(p.GetFloat("dropout"), 0.0);
  EXPECT_EQ(p.GetFloat("init_std"), 0.02);
  EXPECT_EQ(p.GetString("preset"), "none");
  // every training parameter with the shared defaults (dtqn's): context 45
  EXPECT_EQ(p.GetInt("context_length"), 45);
  for (const ParamSpec& spec : rl::DqnParams()) {
    ASSERT_TRUE(p.Has(spec.name)) << spec.name;
    EXPECT_EQ(p.Get(spec.name), spec.default_value) << spec.name;
  }
  const ModelConfig c = ModelConfigFromParams(p, 24, 4);
  EXPECT_EQ(c.stack, 4);
  EXPECT_EQ(c.hidden, (std::vector<int>{256, 256}));
  EXPECT_FALSE(c.gelu);
}

TEST(FramestackParamsTest,
     PresetsSetTheSharedTrainingValuesAndKeysOverrideThem) {
  const ParamSet paper = Resolve({{"preset", {std::string("paper-code"), {}}}});
  for (const auto& [k, v] : rl::PaperCodeTraining())
    EXPECT_EQ(paper.Get(k), v) << k;
  EXPECT_EQ(paper.GetInt("stack"), 4);  // the network keeps its settings
  const ParamSet dtqn = Resolve({{"preset", {std::string("dtqn"), {}}},
                                 {"batch_size", {int64_t{16}, {}}}});
  EXPECT_EQ(dtqn.GetString("replay"), "episodic");
  EXPECT_EQ(dtqn.GetInt("context_length"), 50);
  EXPECT_EQ(dtqn.GetInt("batch_size"), 16);
  const ParamSet tiny = Resolve({{"preset", {std::string("tiny"), {}}}});
  EXPECT_EQ(tiny.GetIntArray("hidden"), (std::vector<int64_t>{16, 16}));
  EXPECT_LE(tiny.GetInt("stack"), tiny.GetInt("context_length"));
  EXPECT_EQ(ModelConfigFromParams(tiny, 24, 4).hidden,
            (std::vector<int>{16, 16}));
  // and it learns within the first episodes
  const EnvSpec env = Spec();
  auto agent = MakeAgent(env, {{"preset", {std::string("tiny"), {}}}});
  Play(*agent, 150);
  EXPECT_GT(dynamic_cast<rl::DqnAgent&>(*agent).updates(), 5);
}

TEST(FramestackParamsTest, BadValuesAreRejected) {
  EXPECT_THROW(Resolve({{"hidden", {std::vector<int64_t>{32, 0}, {}}}}),
               ConfigError);
  EXPECT_THROW(Resolve({{"activation", {std::string("tanh"), {}}}}),
               ConfigError);
  EXPECT_THROW(Resolve({{"stack", {int64_t{0}, {}}}}), ConfigError);
  EXPECT_THROW(Resolve({{"stak", {int64_t{2}, {}}}}), ConfigError);
  const ParamSet too_long = Resolve(
      {{"stack", {int64_t{9}, {}}}, {"context_length", {int64_t{8}, {}}}});
  try {
    ModelConfigFromParams(too_long, 24, 4);
    FAIL() << "expected an error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("stack"), std::string::npos)
        << e.what();
  }
  const ParamSet linear = Resolve({{"hidden", {std::vector<int64_t>{}, {}}}});
  EXPECT_TRUE(ModelConfigFromParams(linear, 24, 4).hidden.empty());
}

// Resuming (Agent::SaveState / LoadState) with dropout, over both replays:
// saved after training and target updates began, with epsilon mid-way.
TEST(FramestackStateTest, ResumesBitForBit) {
  const EnvSpec env = Spec();
  for (const std::string replay : {"flat", "episodic"}) {
    SCOPED_TRACE(replay);
    auto user = SmallAgent();
    user["dropout"] = {0.2, {}};
    user["replay"] = {replay, {}};
    user["clear_context_on_reset"] = {replay == "episodic", {}};
    test_support::CheckResume([&] { return MakeAgent(env, user); }, 4, 4);
  }
}

TEST(FramestackStateTest, LoadStateRefusesTheStateOfAnotherNetwork) {
  const EnvSpec env = Spec();
  const auto saved = MakeAgent(env);
  Play(*saved, 30);
  auto wider = SmallAgent();
  wider["hidden"] = {std::vector<int64_t>{64, 32}, {}};
  const auto other = MakeAgent(env, wider);
  test_support::ExpectRefusesTheStateOf(
      *saved, *other, "tensor mlp.0.weight [32, 24] in the state, mlp.0.weight [64, 24] in this agent");
}

// The acting rule, frozen mode, Reconfigure and the README
// (tests/testing/dqn_agent_tests.h); the acting pass computes only what
// acting needs, so it agrees with the full pass up to float rounding (a
// window other than the replay's differs by orders of magnitude more).
NAVLAB_DQN_AGENT_TESTS(Framestack, "framestack_dqn", 1e-5)

}  // namespace
}  // namespace navlab::framestack_dqn
