#include "dtqn.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "navlab/error.h"
#include "navlab/nn/gemm.h"
#include "navlab/params.h"
#include "navlab/state.h"
#include "testing/agent_testing.h"
#include "testing/allocation_counter.h"
#include "testing/dqn_agent_tests.h"
#include "testing/gradient_check.h"
#include "testing/internals_testing.h"

namespace navlab::dtqn {
namespace {

using test_support::GradientError;
using test_support::MatrixD;
using test_support::ParameterGradientError;
using test_support::RandomMatrix;

ModelConfig Small() {
  ModelConfig c;
  c.obs_dim = 5;
  c.num_actions = 3;
  c.max_len = 6;
  c.d_model = 8;
  c.heads = 2;
  c.layers = 2;
  c.ffn = 12;
  c.init_std = 0.3;  // large enough that every path carries gradient
  return c;
}

struct Variant {
  const char* name;
  bool pre_ln, gelu, mlp_head, qkv_bias;
  double dropout;
};

ModelConfig SmallVariant(const Variant& v) {
  ModelConfig c = Small();
  c.pre_ln = v.pre_ln;
  c.gelu = v.gelu;
  c.mlp_head = v.mlp_head;
  c.qkv_bias = v.qkv_bias;
  c.dropout = v.dropout;
  return c;
}

class ModelGradientTest : public ::testing::TestWithParam<Variant> {};

// The whole network, end to end, against finite differences in double.
TEST_P(ModelGradientTest, MatchesFiniteDifferences) {
  const Variant v = GetParam();
  const ModelConfig c = SmallVariant(v);
  Model<double> model(c);
  Rng rng(1);
  model.Init(rng);
  const int batch = 2, length = 5;
  MatrixD obs = RandomMatrix(batch * length, c.obs_dim, rng);
  MatrixD r = RandomMatrix(batch * length, c.num_actions, rng);
  MatrixD q(batch * length, c.num_actions);
  auto loss = [&] {
    Rng fixed(7);  // the same dropout masks at every evaluation
    model.Forward(obs, batch, length, v.dropout > 0, fixed, q);
    return (q.array() * r.array()).sum();
  };
  nn::ParameterList<double> params = model.Parameters();
  nn::ZeroGrad(params);
  loss();
  model.Backward(r);
  std::string worst;
  EXPECT_LT(ParameterGradientError(params, loss, &worst), 1e-6) << worst;
}

INSTANTIATE_TEST_SUITE_P(
    Variants, ModelGradientTest,
    ::testing::Values(Variant{"paper", true, true, false, false, 0.0},
                      Variant{"paper_dropout", true, true, false, false, 0.4},
                      Variant{"dtqn", false, false, true, true, 0.0},
                      Variant{"dtqn_dropout", false, false, true, true, 0.3}),
    [](const auto& test) { return std::string(test.param.name); });

// Acting's fast path (the last position only) against the full forward pass
// it replaces: the same Q-values up to float rounding, with dropout on or
// off, for every window length, and the same draws from the Rng.
template <typename T>
void ExpectForwardLastMatchesForward(const ModelConfig& c, double tolerance) {
  Model<T> model(c);
  Rng init(5);
  model.Init(init);
  const nn::Matrix<T> obs = RandomMatrix(c.max_len, c.obs_dim, init).cast<T>();
  for (const int n : {1, 2, c.max_len / 2 + 1, c.max_len}) {
    for (const bool dropout : {false, true}) {
      SCOPED_TRACE("n = " + std::to_string(n) + (dropout ? ", dropout" : ""));
      nn::Matrix<T> full(n, c.num_actions), last(1, c.num_actions);
      Rng r_full(11), r_last(11);
      model.Forward(obs.topRows(n), 1, n, dropout, r_full, full);
      model.ForwardLast(obs.topRows(n), dropout, r_last, last);
      const double scale = 1.0 + full.row(n - 1).cwiseAbs().maxCoeff();
      EXPECT_LE((full.row(n - 1) - last).cwiseAbs().maxCoeff(), tolerance * scale)
          << "full " << full.row(n - 1) << "\nlast " << last;
      EXPECT_EQ(r_full.Next(), r_last.Next()) << "different draws from the Rng";
      if (dropout && c.dropout > 0 && n == c.max_len) {
        // the masks did act (else the dropout half of this test is vacuous)
        nn::Matrix<T> clean(1, c.num_actions);
        model.ForwardLast(obs.topRows(n), false, r_last, clean);
        EXPECT_GT((clean - last).cwiseAbs().maxCoeff(), 100 * tolerance * scale);
      }
    }
  }
}

// (in the gradient test's suite, to run over the same variants)
TEST_P(ModelGradientTest, ForwardLastMatchesTheLastRowOfForward) {
  ExpectForwardLastMatchesForward<double>(SmallVariant(GetParam()), 1e-12);
}

TEST(ModelTest, ForwardLastMatchesForwardAtThePaperSize) {
  ModelConfig c;  // d 128, 8 heads (the SIMD attention kernels), L 45, dropout 0.4
  ExpectForwardLastMatchesForward<float>(c, 2e-5);
  ExpectForwardLastMatchesForward<double>(c, 1e-12);
}

// The acting pass's attention weights (ForwardLast with `attention`: the
// last query's, every layer and head) against the full pass's
// (Forward, then each block's LastQueryWeights): equal up to float rounding,
// with dropout on or off (the same masks upstream, as both draw alike), for
// every window length; each row is a softmax (>= 0, sums to 1). Asking for
// them changes neither the Q-values (bits) nor the draws.
template <typename T>
void ExpectActingAttentionMatchesForward(const ModelConfig& c,
                                         double tolerance) {
  Model<T> model(c);
  Rng init(5);
  model.Init(init);
  const nn::Matrix<T> obs = RandomMatrix(c.max_len, c.obs_dim, init).cast<T>();
  const int rows = c.layers * c.heads;
  double spread = 0.0;  // the largest |w - 1/n| seen
  for (const int n : {1, 2, c.max_len / 2 + 1, c.max_len}) {
    for (const bool dropout : {false, true}) {
      SCOPED_TRACE("n = " + std::to_string(n) + (dropout ? ", dropout" : ""));
      nn::Matrix<T> full(n, c.num_actions), last(1, c.num_actions),
          plain(1, c.num_actions);
      nn::Matrix<T> acting(rows, n), expected(rows, n);
      Rng r_full(11), r_last(11), r_plain(11);
      model.Forward(obs.topRows(n), 1, n, dropout, r_full, full);
      for (int l = 0; l < c.layers; ++l) {
        model.block(l).attention().LastQueryWeights(expected.data() +
                                                    l * c.heads * n);
      }
      model.ForwardLast(obs.topRows(n), dropout, r_last, last, acting.data());
      model.ForwardLast(obs.topRows(n), dropout, r_plain, plain);
      EXPECT_EQ(last, plain) << "recording changed the Q-values";
      EXPECT_EQ(r_last.Next(), r_plain.Next()) << "recording changed the draws";
      EXPECT_LE((acting - expected).cwiseAbs().maxCoeff(), tolerance)
          << "acting\n"
          << acting << "\nfull pass\n"
          << expected;
      for (int r = 0; r < rows; ++r) {
        EXPECT_GE(acting.row(r).minCoeff(), T(0));
        EXPECT_NEAR(static_cast<double>(acting.row(r).sum()), 1.0,
                    tolerance * n);
      }
      spread = std::max(
          spread,
          static_cast<double>((acting.array() - T(1) / T(n)).abs().maxCoeff()));
    }
  }
  EXPECT_GT(spread, 1000 * tolerance)
      << "uniform weights: a vacuous comparison";
}

TEST_P(ModelGradientTest, ActingAttentionMatchesTheLastRowOfForward) {
  ExpectActingAttentionMatchesForward<double>(SmallVariant(GetParam()), 1e-12);
}

TEST(ModelTest, ActingAttentionMatchesForwardAtThePaperSize) {
  ModelConfig
      c;  // d 128, 8 heads (the SIMD attention kernels), L 45, dropout 0.4
  c.init_std = 0.1;  // attention that is not near uniform
  ExpectActingAttentionMatchesForward<float>(c, 2e-6);
  c.layers = 1;  // the acting pass's own attention only
  ExpectActingAttentionMatchesForward<float>(c, 2e-6);
}

// The experimental bf16 products (precision = "bf16") against fp32 at the
// paper's size (8 windows of 45, dropout on with the same masks): the
// Q-values agree to 1% of their scale and every parameter's gradient to 5%
// (norm of the difference over the norm), and the acting pass agrees with
// the full pass as closely. Measured: 0.25% and 0.45%.
TEST(ModelTest, Bf16AgreesWithFp32AtThePaperSize) {
  const ModelConfig c;
  Model<float> model(c);
  Rng init(5);
  model.Init(init);
  const int batch = 8, length = c.max_len;
  const nn::Matrix<float> obs =
      RandomMatrix(batch * length, c.obs_dim, init).cast<float>();
  const nn::Matrix<float> dq =
      RandomMatrix(batch * length, c.num_actions, init).cast<float>();
  nn::ParameterList<float> params = model.Parameters();
  auto run = [&](nn::GemmPrecision precision, nn::Matrix<float>& q,
                 std::vector<nn::Matrix<float>>& grads, nn::Matrix<float>& last) {
    const nn::ScopedGemmPrecision scope(precision);
    Rng masks(11);
    model.Forward(obs, batch, length, true, masks, q);
    nn::ZeroGrad(params);
    model.Backward(dq);
    grads.clear();
    for (const auto* p : params) grads.push_back(p->grad);
    Rng act(12);
    model.ForwardLast(obs.topRows(length), true, act, last);
  };
  nn::Matrix<float> q32(batch * length, c.num_actions), q16 = q32;
  nn::Matrix<float> last32(1, c.num_actions), last16 = last32;
  std::vector<nn::Matrix<float>> g32, g16;
  run(nn::GemmPrecision::kFp32, q32, g32, last32);
  run(nn::GemmPrecision::kBf16, q16, g16, last16);
  const double scale = q32.cwiseAbs().maxCoeff();
  ASSERT_GT(scale, 0.0);
  const double q_err = (q16 - q32).cwiseAbs().maxCoeff() / scale;
  EXPECT_LT(q_err, 0.01);
  EXPECT_GT(q_err, 1e-5) << "bf16 made no difference: not rounded?";
  EXPECT_LT((last16 - last32).cwiseAbs().maxCoeff() / scale, 0.01);
  std::string worst_name;
  const double worst =
      test_support::WorstRelativeGradientDifference(params, g32, g16, &worst_name);
  EXPECT_LT(worst, 0.05) << worst_name;
  std::cout << "bf16 against fp32: Q " << q_err << ", worst gradient " << worst << " ("
            << worst_name << ")\n";
}

TEST(ModelTest, ParameterNamesAndShapesFollowThePyTorchPeer) {
  ModelConfig c;  // the paper's network
  Model<float> model(c);
  std::map<std::string, std::vector<int64_t>> shapes;
  int64_t count = 0;
  for (const auto* p : model.Parameters()) {
    shapes[p->name] = p->shape;
    count += p->size();
  }
  EXPECT_EQ(shapes["embed.weight"], (std::vector<int64_t>{128, 24}));
  EXPECT_EQ(shapes["pos"], (std::vector<int64_t>{1, 45, 128}));
  EXPECT_EQ(shapes["blocks.1.attn.qkv.weight"], (std::vector<int64_t>{384, 128}));
  EXPECT_EQ(shapes.count("blocks.1.attn.qkv.bias"), 0u);  // paper code: no bias
  EXPECT_EQ(shapes["blocks.0.fc1.weight"], (std::vector<int64_t>{512, 128}));
  EXPECT_EQ(shapes["ln_f.weight"], (std::vector<int64_t>{128}));
  EXPECT_EQ(shapes["head.weight"], (std::vector<int64_t>{4, 128}));
  // per block: 2 LN (512) + qkv 49152 + proj 16512 + fc1 66048 + fc2 65664
  const int64_t block = 512 + 49152 + 16512 + 66048 + 65664;
  EXPECT_EQ(count, 24 * 128 + 128 + 45 * 128 + 2 * block + 256 + 4 * 128 + 4);
}

TEST(ModelTest, PositionsSeeOnlyThePast) {
  ModelConfig c = Small();
  c.dropout = 0.0;
  Model<float> model(c);
  Rng rng(2);
  model.Init(rng);
  nn::Matrix<float> obs = nn::Matrix<float>::Random(6, c.obs_dim), q1(6, 3), q2(6, 3);
  model.Forward(obs, 1, 6, false, rng, q1);
  obs.row(5).setConstant(3.0f);
  model.Forward(obs, 1, 6, false, rng, q2);
  EXPECT_EQ(q1.topRows(5), q2.topRows(5));
  EXPECT_NE(q1.row(5), q2.row(5));
}

// --- the agent ------------------------------------------------------------

EnvSpec Spec() { return test_support::FakeEnvSpec(); }

std::map<std::string, UserValue> SmallAgent() {
  return {{"d_model", {int64_t{16}, {}}},  {"heads", {int64_t{2}, {}}},
          {"ffn", {int64_t{32}, {}}},      {"context_length", {int64_t{8}, {}}},
          {"batch_size", {int64_t{4}, {}}}, {"min_replay", {int64_t{20}, {}}},
          {"train_every", {int64_t{2}, {}}}, {"target_update_every", {int64_t{15}, {}}},
          {"lr", {1e-3, {}}}};
}

std::unique_ptr<Agent> MakeAgent(const EnvSpec& env,
                                 std::map<std::string, UserValue> user = SmallAgent(),
                                 uint64_t seed = 3) {
  return test_support::MakeAgentFrom(Describe(), env, user, seed);
}

void Play(Agent& agent, int steps) { test_support::PlayFakeWorld(agent, steps); }

using test_support::GreedyQ;

// At the paper's size (B = 64, L = 45, d = 128), once warmed up, a training
// step (sample, target forward, forward, backward, Adam) and an acting step
// allocate nothing, on one thread and with a helper thread.
class PaperSizeStepTest : public ::testing::TestWithParam<int> {};

TEST_P(PaperSizeStepTest, DoesNotAllocate) {
  EnvSpec env = Spec();
  const auto agent = test_support::MakeAgentFrom(
      Describe(), env,
      {{"preset", {std::string("paper-code"), {}}},
       {"min_replay", {int64_t{60}, {}}},
       {"train_every", {int64_t{1}, {}}}},
      3, /*num_threads=*/GetParam());
  auto& dqn = dynamic_cast<rl::DqnAgent&>(*agent);
  std::vector<float> obs(6, 0.5f), next(6, 0.25f);
  Transition tr;
  tr.observation = obs;
  tr.next_observation = next;
  agent->BeginEpisode(0);
  auto step = [&] {
    tr.action = agent->Act(obs, StepInfo{});
    agent->Observe(tr);
  };
  for (int i = 0; i < 64; ++i) step();
  ASSERT_GE(dqn.updates(), 2);
  const int64_t updates = dqn.updates();
  const long before = test_support::AllocationCount();
  step();
  step();
  EXPECT_EQ(test_support::AllocationCount(), before);
  EXPECT_EQ(dqn.updates(), updates + 2);
}

INSTANTIATE_TEST_SUITE_P(Threads, PaperSizeStepTest, ::testing::Values(1, 2));

// With a recorder (navlab/internals.h), every eval Act reports the acting
// query's weights for each layer and head, over the keys of the acting
// window: min(t + 1, L) at step t of an episode when the context is
// cleared at episode starts (L = context_length; dtqn has no burn-in), and
// growing on to L over episode starts when it is kept (from the empty
// window of a fresh agent). They are those of a full Forward over the
// window, and recording changes no Q-value bit, dropout masks included.
class DtqnRecordingTest : public ::testing::TestWithParam<bool> {};

TEST_P(DtqnRecordingTest, ReportsTheActingQuerysAttentionOverTheWindow) {
  const bool clear = GetParam();
  const EnvSpec env = Spec();
  auto user = SmallAgent();  // 2 layers, 2 heads, context 8, dropout 0.4
  user["clear_context_on_reset"] = {clear, {}};
  user["init_std"] = {0.2, {}};  // attention that is not near uniform
  auto recorded = MakeAgent(env, user), plain = MakeAgent(env, user);
  user["eval_dropout"] = {false, {}};
  auto clean = MakeAgent(env, user);  // for the recomputation
  for (Agent* a : {recorded.get(), plain.get(), clean.get()})
    a->SetMode(Agent::Mode::kEval);
  test_support::RecordedInternals sink, clean_sink;
  recorded->SetRecorder(&sink);
  clean->SetRecorder(&clean_sink);
  auto& net =
      dynamic_cast<DtqnNetwork&>(dynamic_cast<rl::DqnAgent&>(*clean).online());
  const int L = 8, layers = 2, heads = 2;
  const auto inputs = test_support::RandomInputs(40, 9);
  nn::Matrix<float> episode(static_cast<Eigen::Index>(inputs.size()), 6);
  int acted = 0;  // Acts so far, over episodes
  for (int e = 0; e < 3; ++e) {
    for (Agent* a : {recorded.get(), plain.get(), clean.get()})
      a->BeginEpisode(e);
    const int steps = 7 + 5 * e;  // shorter and longer than L
    for (int t = 0; t < steps; ++t, ++acted) {
      SCOPED_TRACE("episode " + std::to_string(e) + " step " +
                   std::to_string(t));
      const std::vector<float>& o = inputs[static_cast<size_t>(acted)];
      std::copy(o.begin(), o.end(), episode.row(acted).data());
      sink.Clear();
      clean_sink.Clear();
      EXPECT_EQ(recorded->Act(o, StepInfo{}), plain->Act(o, StepInfo{}));
      const auto q = recorded->ActionValues(), q_plain = plain->ActionValues();
      EXPECT_TRUE(
          std::equal(q.begin(), q.end(), q_plain.begin(), q_plain.end()))
          << "recording changed a Q-value";
      clean->Act(o, StepInfo{});
      const int n = clear ? std::min(t + 1, L) : std::min(acted + 1, L);
      ASSERT_EQ(sink.attention.size(), static_cast<size_t>(layers * heads));
      ASSERT_EQ(clean_sink.attention.size(),
                static_cast<size_t>(layers * heads));
      for (size_t i = 0; i < sink.attention.size(); ++i) {
        const auto& r = sink.attention[i];
        EXPECT_EQ(r.layer, static_cast<int>(i) / heads);
        EXPECT_EQ(r.head, static_cast<int>(i) % heads);
        ASSERT_EQ(r.weights.size(), static_cast<size_t>(n));
        double sum = 0.0;
        for (float w : r.weights) sum += w;
        EXPECT_NEAR(sum, 1.0, 1e-5);
      }
      // the clean agent's weights against a full pass over its window
      nn::Matrix<float> q_full(n, 4), expected(layers * heads, n);
      Rng unused(0);
      net.model().Forward(episode.middleRows(acted + 1 - n, n), 1, n, false,
                          unused, q_full);
      for (int l = 0; l < layers; ++l) {
        net.model().block(l).attention().LastQueryWeights(expected.data() +
                                                          l * heads * n);
      }
      double worst = 0.0;
      for (size_t i = 0; i < clean_sink.attention.size(); ++i) {
        for (int j = 0; j < n; ++j) {
          worst = std::max(
              worst,
              std::abs(static_cast<double>(
                  clean_sink.attention[i].weights[static_cast<size_t>(j)] -
                  expected(static_cast<Eigen::Index>(i), j))));
        }
      }
      EXPECT_LT(worst, 1e-6);
    }
    for (Agent* a : {recorded.get(), plain.get(), clean.get()}) a->EndEpisode();
  }
  // a null recorder stops it
  recorded->SetRecorder(nullptr);
  sink.Clear();
  recorded->Act(inputs[0], StepInfo{});
  EXPECT_TRUE(sink.attention.empty());
}

INSTANTIATE_TEST_SUITE_P(Context, DtqnRecordingTest,
                         ::testing::Values(true, false), [](const auto& test) {
                           return test.param ? "cleared" : "kept";
                         });

TEST(DtqnAgentTest, TrainsAndIsDeterministic) {
  const EnvSpec env = Spec();
  auto a = MakeAgent(env), b = MakeAgent(env), c = MakeAgent(env, SmallAgent(), 4);
  Play(*a, 200);
  Play(*b, 200);
  Play(*c, 200);
  auto& da = dynamic_cast<rl::DqnAgent&>(*a);
  EXPECT_GT(da.updates(), 50);
  std::vector<std::vector<float>> probe(5, std::vector<float>(6, 0.25f));
  const auto qa = GreedyQ(*a, probe), qb = GreedyQ(*b, probe), qc = GreedyQ(*c, probe);
  EXPECT_EQ(qa, qb);  // same seed: bit for bit
  EXPECT_NE(qa, qc);  // another seed: another network
}

// A helper thread (AgentContext::num_threads = 2: the target network's
// forward pass, and the weight gradients of the backward pass) gives the
// same bits, with dropout in both networks, whose passes draw from one
// stream, and with double DQN. The sizes are large enough for the layers'
// products to go to the helper (nn::WorthAHelper).
TEST(DtqnAgentTest, ASecondThreadGivesTheSameBits) {
  const EnvSpec env = Spec();
  std::vector<std::vector<float>> probe(5, std::vector<float>(6, 0.25f));
  for (const bool double_dqn : {false, true}) {
    SCOPED_TRACE(double_dqn ? "double DQN" : "DQN");
    auto user = SmallAgent();
    user["d_model"] = {int64_t{64}, {}};
    user["ffn"] = {int64_t{256}, {}};
    user["context_length"] = {int64_t{16}, {}};
    user["batch_size"] = {int64_t{16}, {}};
    user["double_dqn"] = {double_dqn, {}};
    user["dropout"] = {0.3, {}};
    user["dropout_target"] = {true, {}};
    auto one = test_support::MakeAgentFrom(Describe(), env, user, 3, 1);
    auto two = test_support::MakeAgentFrom(Describe(), env, user, 3, 2);
    Play(*one, 200);
    Play(*two, 200);
    EXPECT_GT(dynamic_cast<rl::DqnAgent&>(*two).updates(), 50);
    EXPECT_EQ(GreedyQ(*one, probe), GreedyQ(*two, probe));
  }
}

TEST(DtqnAgentTest, SaveLoadGivesIdenticalQValues) {
  // the acting window must start empty in both agents, and greedy Q-values
  // come without dropout masks (which the agents would draw apart)
  const EnvSpec env = Spec();
  auto user = SmallAgent();
  user["clear_context_on_reset"] = {true, {}};
  user["eval_dropout"] = {false, {}};
  auto a = MakeAgent(env, user);
  Play(*a, 150);
  const auto dir = std::filesystem::temp_directory_path() / "dtqn_test_checkpoint";
  std::filesystem::create_directories(dir);
  a->Save(dir);
  EXPECT_TRUE(std::filesystem::exists(dir / "model.safetensors"));
  auto b = MakeAgent(env, user, 99);  // other initial weights
  b->Load(dir);
  std::vector<std::vector<float>> probe;
  Rng rng(8);
  for (int i = 0; i < 10; ++i) {
    probe.emplace_back(6);
    for (float& x : probe.back()) x = rng.UniformFloat();
  }
  EXPECT_EQ(GreedyQ(*a, probe), GreedyQ(*b, probe));
  // a checkpoint of another shape is refused with the tensor's name
  user["d_model"] = {int64_t{32}, {}};
  auto wrong = MakeAgent(env, user);
  try {
    wrong->Load(dir);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("embed.weight"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

TEST(DtqnAgentTest, PaperCounters) {
  // Pre-fill: random and uncounted until the replay holds > min_replay; then
  // a train step every train_every counted steps.
  const EnvSpec env = Spec();
  auto user = SmallAgent();
  user["min_replay"] = {int64_t{30}, {}};
  user["train_every"] = {int64_t{21}, {}};
  auto a = MakeAgent(env, user);
  auto& da = dynamic_cast<rl::DqnAgent&>(*a);
  Play(*a, 31);
  EXPECT_EQ(da.env_steps(), 0);
  Play(*a, 21);  // counted steps 0..20: none trains (the counter reaches 21 at step 21)
  EXPECT_EQ(da.updates(), 0);
  Play(*a, 1);
  EXPECT_EQ(da.updates(), 1);
  Play(*a, 42);
  EXPECT_EQ(da.updates(), 3);
  EXPECT_NEAR(da.epsilon(), 0.05 + 0.9 * std::exp(-64.0 / 10000.0), 1e-12);
}

TEST(DtqnParamsTest, PresetsSetTheirValuesAndKeysOverrideThem) {
  const PluginDescriptor d = Describe();
  auto resolve = [&](std::map<std::string, UserValue> user) {
    return ResolveParams(d.name, d.params, d.presets, user);
  };
  const ParamSet paper = resolve({{"preset", {std::string("paper-code"), {}}}});
  EXPECT_EQ(paper.GetInt("train_every"), 21);
  EXPECT_EQ(paper.GetInt("target_update_every"), 10001);
  EXPECT_FALSE(paper.GetBool("bootstrap_truncated"));
  const ParamSet dtqn = resolve({{"preset", {std::string("dtqn"), {}}},
                                 {"batch_size", {int64_t{16}, {}}}});
  EXPECT_EQ(dtqn.GetString("norm"), "post");
  EXPECT_EQ(dtqn.GetString("replay"), "episodic");
  EXPECT_EQ(dtqn.GetInt("batch_size"), 16);
  const ParamSet seven = resolve({{"heads", {int64_t{7}, {}}}});
  EXPECT_THROW(ModelConfigFromParams(seven, 24, 4), ConfigError);
}

// Resuming (Agent::SaveState / LoadState) with dropout everywhere and double
// DQN, over both replays: saved after training and target updates began,
// with epsilon mid-way.
TEST(DtqnStateTest, ResumesBitForBit) {
  const EnvSpec env = Spec();
  for (const std::string replay : {"flat", "episodic"}) {
    SCOPED_TRACE(replay);
    auto user = SmallAgent();
    user["dropout"] = {0.2, {}};
    user["replay"] = {replay, {}};
    user["clear_context_on_reset"] = {replay == "episodic", {}};
    user["double_dqn"] = {true, {}};
    test_support::CheckResume([&] { return MakeAgent(env, user); }, 4, 4);
  }
}

TEST(DtqnStateTest, LoadStateRefusesTheStateOfAnotherNetwork) {
  const EnvSpec env = Spec();
  const auto saved = MakeAgent(env);
  Play(*saved, 30);
  auto wider = SmallAgent();
  wider["d_model"] = {int64_t{32}, {}};
  const auto other = MakeAgent(env, wider);
  test_support::ExpectRefusesTheStateOf(
      *saved, *other, "tensor embed.weight [16, 6] in the state, embed.weight [32, 6] in this agent");
}

// The state of the paper's DTQN trial (preset paper-code, L = 45, the maze's
// 24 observation values and 4 actions) once its replay is full (50,000
// transitions, episodes of 100 steps): its size, checked against the raw
// content, and the time of SaveState, StateFile::Save (with its fsync) and
// the way back, printed for docs/PERFORMANCE.md (a measurement, not a check).
TEST(DtqnStateTest, PaperTrialStateWithAFullReplay) {
  EnvSpec env;
  env.name = "paper maze";
  env.num_actions = 4;
  env.max_episode_steps = 500;
  for (int i = 0; i < 24; ++i) env.observation.elements.push_back({"o" + std::to_string(i)});
  // the pre-fill never ends, so the replay fills without training; then one
  // training step: the tensors and moments of the paper's trial
  const std::map<std::string, UserValue> user = {{"preset", {std::string("paper-code"), {}}},
                                                 {"context_length", {int64_t{45}, {}}},
                                                 {"min_replay", {int64_t{60000}, {}}}};
  const auto agent = test_support::MakeAgentFrom(Describe(), env, user, 3);
  auto& dqn = dynamic_cast<rl::DqnAgent&>(*agent);
  Rng world(1);
  std::vector<float> obs(24), next(24);
  for (int k = 0; k < 500; ++k) {
    for (float& x : obs) x = 20.0f * world.UniformFloat();
    agent->BeginEpisode(k);
    for (int t = 0; t < 100; ++t) {
      Transition tr;
      tr.observation = obs;
      tr.action = agent->Act(obs, StepInfo{});
      for (float& x : next) x = 20.0f * world.UniformFloat();
      tr.next_observation = next;
      tr.terminated = t == 99;
      agent->Observe(tr);
      obs = next;
    }
    agent->EndEpisode();
  }
  dqn.TrainStep();
  ASSERT_EQ(dqn.replay().size(), 50000);

  using Clock = std::chrono::steady_clock;
  const auto ms = [](Clock::duration d) {
    return std::chrono::duration<double, std::milli>(d).count();
  };
  const auto path = std::filesystem::temp_directory_path() /
                    ("navlab_dtqn_paper_state_" + std::to_string(::getpid()) + ".bin");
  StateFile file;
  const auto t0 = Clock::now();
  agent->SaveState(file.Section("agent"));
  const auto t1 = Clock::now();
  file.Save(path);
  const auto t2 = Clock::now();
  const uint64_t size = StateFile::SizeOf(path);
  const StateFile loaded = StateFile::Load(path);
  const auto t3 = Clock::now();
  const auto fresh = test_support::MakeAgentFrom(Describe(), env, user, 3);
  const auto t4 = Clock::now();
  fresh->LoadState(loaded.Reader("agent"));
  const auto t5 = Clock::now();
  std::filesystem::remove(path);

  // compact: the raw content (online and target values, Adam's two moments;
  // per transition its observation, reward, action, three flags and one
  // byte for whether its next observation is the next one's, plus the
  // episodes' last next observations) and names and counts on top
  int64_t parameters = 0;
  for (const nn::Parameter<float>* p : dqn.online().Parameters()) parameters += p->size();
  const int64_t payload = 4 * 4 * parameters + 50000 * (24 * 4 + 4 + 4 + 3 + 1) + 500 * 24 * 4;
  EXPECT_GT(static_cast<int64_t>(size), payload);
  EXPECT_LT(static_cast<double>(size), 1.005 * static_cast<double>(payload));
  std::cout << "paper DTQN trial state, full replay: " << size << " bytes (" << parameters
            << " parameters per network); SaveState " << ms(t1 - t0) << " ms, StateFile::Save "
            << ms(t2 - t1) << " ms; StateFile::Load " << ms(t3 - t2) << " ms, LoadState "
            << ms(t5 - t4) << " ms\n";
}

// The acting rule, frozen mode, Reconfigure and the README
// (tests/testing/dqn_agent_tests.h); the acting pass computes only what
// acting needs, so it agrees with the full pass up to float rounding (a
// window other than the replay's differs by orders of magnitude more).
NAVLAB_DQN_AGENT_TESTS(Dtqn, "dtqn", 1e-5)

}  // namespace
}  // namespace navlab::dtqn
