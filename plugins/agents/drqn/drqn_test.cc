#include "drqn.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "navlab/error.h"
#include "navlab/params.h"
#include "testing/agent_testing.h"
#include "testing/allocation_counter.h"
#include "testing/gemm_backend_guard.h"
#include "testing/gradient_check.h"
#include "testing/internals_testing.h"
#include "testing/readme_check.h"

namespace navlab::drqn {
namespace {

using test_support::MatrixD;
using test_support::ParameterGradientError;
using test_support::RandomMatrix;

class ModelGradientTest : public ::testing::TestWithParam<bool> {};

// A network small enough for finite differences in double.
ModelConfig SmallConfig(bool lstm) {
  ModelConfig c;
  c.obs_dim = 5;
  c.num_actions = 3;
  c.embed = 6;
  c.hidden = 7;
  c.lstm = lstm;
  c.init_std = 0.4;
  return c;
}

// The whole network against finite differences in double, GRU and LSTM.
TEST_P(ModelGradientTest, MatchesFiniteDifferences) {
  const ModelConfig c = SmallConfig(GetParam());
  Model<double> model(c);
  Rng rng(1);
  model.Init(rng);
  const int batch = 3, length = 4;
  MatrixD obs = RandomMatrix(batch * length, c.obs_dim, rng);
  MatrixD r = RandomMatrix(batch * length, c.num_actions, rng);
  MatrixD q(batch * length, c.num_actions);
  auto loss = [&] {
    model.Forward(obs, batch, length, nullptr, q);
    return (q.array() * r.array()).sum();
  };
  nn::ParameterList<double> params = model.Parameters();
  nn::ZeroGrad(params);
  loss();
  model.Backward(r);
  std::string worst;
  EXPECT_LT(ParameterGradientError(params, loss, &worst), 1e-6) << worst;
}

INSTANTIATE_TEST_SUITE_P(Cells, ModelGradientTest, ::testing::Values(false, true),
                         [](const auto& test) { return test.param ? "lstm" : "gru"; });

// The model keeps its activations time-major and reorders only obs and q:
// sequence b of a batch gets what it gets alone, and the batch's parameter
// gradients are the sum of the sequences'. A reordering missed or done twice
// mixes sequences and fails this (the gradient check above cannot see it:
// its loss is a fixed function of the same wrong network).
TEST_P(ModelGradientTest, BatchRowsAreIndependent) {
  const ModelConfig c = SmallConfig(GetParam());
  Model<double> model(c);
  Rng rng(2);
  model.Init(rng);
  const int batch = 3, length = 4;
  const MatrixD obs = RandomMatrix(batch * length, c.obs_dim, rng);
  const MatrixD dq = RandomMatrix(batch * length, c.num_actions, rng);
  nn::ParameterList<double> params = model.Parameters();
  MatrixD q(batch * length, c.num_actions);
  nn::ZeroGrad(params);
  model.Forward(obs, batch, length, nullptr, q);
  model.Backward(dq);
  std::vector<MatrixD> batch_grads, summed;
  for (const nn::Parameter<double>* p : params) {
    batch_grads.push_back(p->grad);
    summed.push_back(MatrixD::Zero(p->grad.rows(), p->grad.cols()));
  }
  for (int b = 0; b < batch; ++b) {
    const MatrixD ob = obs.middleRows(b * length, length);
    const MatrixD dqb = dq.middleRows(b * length, length);
    MatrixD qb(length, c.num_actions);
    nn::ZeroGrad(params);
    model.Forward(ob, 1, length, nullptr, qb);
    model.Backward(dqb);
    EXPECT_LT((q.middleRows(b * length, length) - qb).cwiseAbs().maxCoeff(), 1e-12) << b;
    for (size_t i = 0; i < params.size(); ++i) summed[i] += params[i]->grad;
  }
  for (size_t i = 0; i < params.size(); ++i) {
    EXPECT_LT((summed[i] - batch_grads[i]).cwiseAbs().maxCoeff(), 1e-12) << params[i]->name;
  }
}

TEST(ModelTest, ParameterNamesFollowThePyTorchPeer) {
  Model<float> model(ModelConfig{});
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const auto* p : model.Parameters()) shapes[p->name] = p->shape;
  EXPECT_EQ(shapes.size(), 8u);
  EXPECT_EQ(shapes["embed.weight"], (std::vector<int64_t>{128, 24}));
  EXPECT_EQ(shapes["gru.weight_ih_l0"], (std::vector<int64_t>{384, 128}));
  EXPECT_EQ(shapes["gru.weight_hh_l0"], (std::vector<int64_t>{384, 128}));
  EXPECT_EQ(shapes["gru.bias_hh_l0"], (std::vector<int64_t>{384}));
  EXPECT_EQ(shapes["head.weight"], (std::vector<int64_t>{4, 128}));
}

TEST(ModelTest, WarmedUpTrainingStepDoesNotAllocate) {
  Model<float> model(ModelConfig{});
  Rng rng(2);
  model.Init(rng);
  nn::Matrix<float> obs = nn::Matrix<float>::Random(8 * 10, 24), q(8 * 10, 4);
  auto step = [&] {
    model.Forward(obs, 8, 10, nullptr, q);
    model.Backward(q);
  };
  step();
  const int64_t before = test_support::AllocationCount();
  step();
  EXPECT_EQ(test_support::AllocationCount(), before);
}

class ModelBf16Test : public ::testing::TestWithParam<bool> {};

// The network at the peer's size in bf16 against fp32, GRU and LSTM: a
// precision check. The batch of 32 makes every per-step recurrent product
// one that rounds (RoundsToBf16), with the recurrent weight rounded once
// per pass (nn::Bf16Operand; that it gives the same bits as rounding per
// product is Bf16Test.PreRoundedOperandGivesTheSameBits).
TEST_P(ModelBf16Test, AgreesWithFp32AtThePeerSize) {
  ModelConfig c;
  c.lstm = GetParam();
  Model<float> model(c);
  Rng init(6);
  model.Init(init);
  const int batch = 32, length = 45;
  const int gates = (c.lstm ? 4 : 3) * c.hidden;
  ASSERT_TRUE(nn::RoundsToBf16(batch, gates, c.hidden));
  const nn::Matrix<float> obs =
      RandomMatrix(batch * length, c.obs_dim, init).cast<float>();
  const nn::Matrix<float> dq =
      RandomMatrix(batch * length, c.num_actions, init).cast<float>();
  nn::ParameterList<float> params = model.Parameters();
  auto run = [&](nn::GemmPrecision precision, nn::Matrix<float>& q,
                 std::vector<nn::Matrix<float>>& grads) {
    const nn::ScopedGemmPrecision scope(precision);
    model.Forward(obs, batch, length, nullptr, q);
    nn::ZeroGrad(params);
    model.Backward(dq);
    grads.clear();
    for (const auto* p : params) grads.push_back(p->grad);
  };
  nn::Matrix<float> q32(batch * length, c.num_actions), q16 = q32;
  std::vector<nn::Matrix<float>> g32, g16;
  run(nn::GemmPrecision::kFp32, q32, g32);
  run(nn::GemmPrecision::kBf16, q16, g16);
  {
    // navlab's buffers for bf16 (the packed operands, the rounded weight)
    // stop growing once warmed up. Checked on Eigen's backend: oneDNN's bf16
    // matmul builds a small argument map inside every execution.
    const test_support::GemmBackendGuard guard;
    nn::SetGemmBackend(nn::GemmBackend::kEigen);
    const nn::ScopedGemmPrecision scope(nn::GemmPrecision::kBf16);
    nn::Matrix<float> q(batch * length, c.num_actions);
    auto step = [&] {
      model.Forward(obs, batch, length, nullptr, q);
      model.Backward(dq);
    };
    step();
    const int64_t before = test_support::AllocationCount();
    step();
    EXPECT_EQ(test_support::AllocationCount(), before);
  }
  const double scale = q32.cwiseAbs().maxCoeff();
  ASSERT_GT(scale, 0.0);
  const double q_err = (q16 - q32).cwiseAbs().maxCoeff() / scale;
  EXPECT_LT(q_err, 0.01);
  EXPECT_GT(q_err, 1e-5) << "bf16 made no difference: not rounded?";
  std::string worst_name;
  const double worst =
      test_support::WorstRelativeGradientDifference(params, g32, g16, &worst_name);
  EXPECT_LT(worst, 0.05) << worst_name;
  std::cout << "bf16 against fp32: Q " << q_err << ", worst gradient " << worst << " ("
            << worst_name << ")\n";
}

INSTANTIATE_TEST_SUITE_P(Cells, ModelBf16Test, ::testing::Values(false, true),
                         [](const auto& test) { return test.param ? "lstm" : "gru"; });

// Carrying the state step by step gives what recomputing over the whole
// episode gives (up to float rounding).
TEST(DrqnNetworkTest, CarriedActingEqualsWindowActing) {
  ModelConfig c;
  c.obs_dim = 6;
  DrqnNetwork carried(c, true), window(c, false);
  Rng a(3), b(3);
  carried.model().Init(a);
  window.model().Init(b);
  nn::Matrix<float> obs = nn::Matrix<float>::Random(12, 6);
  std::vector<float> q1(4), q2(4);
  Rng unused(0);
  for (int t = 0; t < 12; ++t) {
    carried.Act(obs.topRows(t + 1), false, unused, q1);
    window.Act(obs.topRows(t + 1), false, unused, q2);
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(q1[k], q2[k], 1e-5f) << t;
  }
  carried.ResetActingState();
  carried.Act(obs.topRows(1), false, unused, q1);
  window.Act(obs.topRows(1), false, unused, q2);
  EXPECT_NEAR(q1[0], q2[0], 1e-6f);
}

EnvSpec Spec() { return test_support::FakeEnvSpec(); }

std::unique_ptr<Agent> MakeAgent(const EnvSpec& env, std::map<std::string, UserValue> user,
                                 uint64_t seed = 3, int num_threads = 1) {
  const PluginDescriptor d = Describe();
  user.insert({"hidden", {int64_t{16}, {}}});
  user.insert({"embed", {int64_t{16}, {}}});
  user.insert({"context_length", {int64_t{8}, {}}});
  user.insert({"batch_size", {int64_t{4}, {}}});
  user.insert({"min_replay", {int64_t{20}, {}}});
  user.insert({"train_every", {int64_t{2}, {}}});
  user.insert({"lr", {1e-3, {}}});
  user.insert({"clear_context_on_reset", {true, {}}});
  return test_support::MakeAgentFrom(d, env, user, seed, num_threads);
}

void Play(Agent& agent, int steps) {
  test_support::PlayFakeWorld(
      agent, steps, {.rewarded_action = 1, .other_reward = 0.0, .episode_length = 10, .truncate = true});
}

std::vector<float> GreedyQ(Agent& agent) {
  return test_support::GreedyQ(agent, test_support::RandomInputs(10, 8));
}

// With a recorder (navlab/internals.h), every eval Act reports the cell
// output h behind its Q-values, H values: for acting = "window" exactly the
// h (Model::FinalState's first H values: for the LSTM h, not c) of a
// Forward from zero over the acting window, whose last row is the Q-values
// acted on; for "carried" the state carried over the episode, which a
// Forward over the whole episode gives up to float rounding. Recording
// changes no Q-value bit.
struct RecordingCase {
  std::string cell, acting;
};

class DrqnRecordingTest : public ::testing::TestWithParam<RecordingCase> {};

TEST_P(DrqnRecordingTest, ReportsTheHiddenStateBehindTheQValues) {
  const RecordingCase& c = GetParam();
  const EnvSpec env = Spec();
  const std::map<std::string, UserValue> user = {{"cell", {c.cell, {}}},
                                                 {"acting", {c.acting, {}}},
                                                 {"burn_in", {int64_t{2}, {}}},
                                                 {"init_std", {0.3, {}}}};
  auto recorded = MakeAgent(env, user), plain = MakeAgent(env, user);
  test_support::RecordedInternals sink;
  recorded->SetRecorder(&sink);
  for (Agent* a : {recorded.get(), plain.get()}) {
    Play(*a, 100);  // trains; recording only reports
    a->SetMode(Agent::Mode::kEval);
  }
  auto& net = dynamic_cast<DrqnNetwork&>(
      dynamic_cast<rl::DqnAgent&>(*recorded).online());
  Model<float> twin(
      net.model().config());  // recomputes, leaving the agent's alone
  nn::CopyValues(net.model().Parameters(), twin.Parameters());
  const int H = 16, L = 8 + 2;  // hidden; context_length + burn_in
  const bool lstm = c.cell == "lstm";
  const auto inputs = test_support::RandomInputs(30, 4);
  nn::Matrix<float> episode(30, 6);
  int acted = 0;
  for (int e = 0; e < 2; ++e) {
    recorded->BeginEpisode(e);
    plain->BeginEpisode(e);
    const int first = acted;
    for (int t = 0; t < 15; ++t, ++acted) {
      SCOPED_TRACE("episode " + std::to_string(e) + " step " +
                   std::to_string(t));
      const std::vector<float>& o = inputs[static_cast<size_t>(acted)];
      std::copy(o.begin(), o.end(), episode.row(acted).data());
      sink.Clear();
      EXPECT_EQ(recorded->Act(o, StepInfo{}), plain->Act(o, StepInfo{}));
      const auto q = recorded->ActionValues(), q_plain = plain->ActionValues();
      ASSERT_EQ(q.size(), 4u);
      EXPECT_TRUE(
          std::equal(q.begin(), q.end(), q_plain.begin(), q_plain.end()))
          << "recording changed a Q-value";
      ASSERT_EQ(sink.hidden.size(), 1u);
      const std::vector<float>& h = sink.hidden[0];
      ASSERT_EQ(h.size(), static_cast<size_t>(H));
      EXPECT_TRUE(sink.attention.empty());
      // carried: over the episode so far; window: over the acting window
      const int n = c.acting == "carried" ? t + 1 : std::min(t + 1, L);
      nn::Matrix<float> q_full(n, 4);
      std::vector<float> state(static_cast<size_t>(lstm ? 2 * H : H));
      twin.Forward(episode.middleRows(first + t + 1 - n, n), 1, n, nullptr,
                   q_full);
      twin.FinalState(state.data());
      for (int k = 0; k < H; ++k) {
        if (c.acting == "window") {
          EXPECT_EQ(h[k], state[k]) << k;
        } else {
          EXPECT_NEAR(h[k], state[k], 1e-5f) << k;
        }
      }
      if (lstm) {
        // h = o * tanh(c): |h| < |tanh(c)|, so h is not c
        for (int k = 0; k < H; ++k)
          EXPECT_LE(std::abs(h[k]), std::tanh(std::abs(state[H + k])));
      }
      for (int a = 0; a < 4; ++a) {
        if (c.acting == "window") {
          EXPECT_EQ(q[a], q_full(n - 1, a));
        } else {
          EXPECT_NEAR(q[a], q_full(n - 1, a), 1e-5f);
        }
      }
    }
    recorded->EndEpisode();
    plain->EndEpisode();
  }
}

INSTANTIATE_TEST_SUITE_P(Cells, DrqnRecordingTest,
                         ::testing::Values(RecordingCase{"gru", "window"},
                                           RecordingCase{"gru", "carried"},
                                           RecordingCase{"lstm", "window"},
                                           RecordingCase{"lstm", "carried"}),
                         [](const auto& test) {
                           return test.param.cell + "_" + test.param.acting;
                         });

class DrqnAgentTest : public ::testing::TestWithParam<std::string> {};

TEST_P(DrqnAgentTest, TrainsDeterministicallyAndSavesExactly) {
  const EnvSpec env = Spec();
  const std::map<std::string, UserValue> user = {{"cell", {GetParam(), {}}},
                                                 {"burn_in", {int64_t{2}, {}}}};
  auto a = MakeAgent(env, user), b = MakeAgent(env, user), c = MakeAgent(env, user, 4);
  Play(*a, 200);
  Play(*b, 200);
  Play(*c, 200);
  EXPECT_GT(dynamic_cast<rl::DqnAgent&>(*a).updates(), 50);
  const auto qa = GreedyQ(*a);
  EXPECT_EQ(qa, GreedyQ(*b));
  EXPECT_NE(qa, GreedyQ(*c));

  const auto dir = std::filesystem::temp_directory_path() / ("drqn_test_" + GetParam());
  std::filesystem::create_directories(dir);
  a->Save(dir);
  auto loaded = MakeAgent(env, user, 77);
  loaded->Load(dir);
  EXPECT_EQ(GreedyQ(*loaded), qa);
  std::filesystem::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Cells, DrqnAgentTest, ::testing::Values("gru", "lstm"));

// A helper thread (AgentContext::num_threads = 2: the target network's
// forward pass, and the weight gradients of the backward pass) gives the
// same bits. The sizes are large enough for the GRU's and the head's
// products to go to the helper (nn::WorthAHelper).
TEST(DrqnAgentTest, ASecondThreadGivesTheSameBits) {
  const EnvSpec env = Spec();
  const std::map<std::string, UserValue> user = {
      {"hidden", {int64_t{64}, {}}},      {"embed", {int64_t{64}, {}}},
      {"context_length", {int64_t{16}, {}}}, {"batch_size", {int64_t{16}, {}}},
      {"burn_in", {int64_t{2}, {}}}};
  auto one = MakeAgent(env, user, 3, 1), two = MakeAgent(env, user, 3, 2);
  Play(*one, 200);
  Play(*two, 200);
  EXPECT_GT(dynamic_cast<rl::DqnAgent&>(*two).updates(), 50);
  EXPECT_EQ(GreedyQ(*one), GreedyQ(*two));
}

TEST(DrqnParamsTest, SharesTheTrainingPresetsWithDtqn) {
  const PluginDescriptor d = Describe();
  const ParamSet p = ResolveParams(d.name, d.params, d.presets,
                                   {{"preset", {std::string("paper-code"), {}}}});
  EXPECT_EQ(p.GetInt("train_every"), 21);
  EXPECT_EQ(p.GetString("replay"), "flat");
  EXPECT_FALSE(p.GetBool("clear_context_on_reset"));
}

// The acting rule (navlab/rl/dqn.h): with acting = "window" the Q-values
// the agent acts on are, bit for bit, those of a training-style pass over
// the window the replay builds, across episode ends, for every replay mode
// and context rule the agent accepts, with and without burn-in (the acting
// window is then burn_in + context_length long).
struct ActingCase {
  std::string replay;
  bool clear;
  int64_t burn_in;
};

class DrqnActingTest : public ::testing::TestWithParam<ActingCase> {};

std::map<std::string, UserValue> ActingUser(const ActingCase& c, const std::string& acting) {
  return {{"acting", {acting, {}}},
          {"replay", {c.replay, {}}},
          {"clear_context_on_reset", {c.clear, {}}},
          {"burn_in", {c.burn_in, {}}},
          {"epsilon_start", {0.2, {}}},
          {"epsilon_end", {0.2, {}}}};
}

TEST_P(DrqnActingTest, ActsOnTheQValuesOfATrainingWindow) {
  const EnvSpec env = Spec();
  auto agent = MakeAgent(env, ActingUser(GetParam(), "window"));
  auto& dqn = dynamic_cast<rl::DqnAgent&>(*agent);
  EXPECT_EQ(dqn.config().window_length(), 8 + GetParam().burn_in);
  const test_support::ActingVsTraining r =
      test_support::CompareActingWithTraining(dqn, 300, 13, 0.0);
  EXPECT_GT(dqn.updates(), 50);
  EXPECT_GT(r.compared, 150);
  EXPECT_EQ(r.differing, 0) << "worst " << r.worst;
  EXPECT_LT(r.worst_whole_window, 1e-5);
}

// The check fails for carried acting, the documented mismatch: its state
// runs over whole episodes (or the whole trial).
TEST_P(DrqnActingTest, CarriedActingDiffersFromTraining) {
  const EnvSpec env = Spec();
  auto agent = MakeAgent(env, ActingUser(GetParam(), "carried"));
  const test_support::ActingVsTraining r = test_support::CompareActingWithTraining(
      dynamic_cast<rl::DqnAgent&>(*agent), 300, 13, 1e-4);
  EXPECT_GT(r.differing, r.compared / 4) << "worst " << r.worst;
}

INSTANTIATE_TEST_SUITE_P(
    Rules, DrqnActingTest,
    ::testing::Values(ActingCase{"flat", false, 0}, ActingCase{"flat", true, 0},
                      ActingCase{"episodic", true, 0}, ActingCase{"flat", false, 2},
                      ActingCase{"flat", true, 2}, ActingCase{"episodic", true, 2}),
    [](const auto& test) {
      return test.param.replay + (test.param.clear ? "_cleared" : "_kept") + "_burn_in_" +
             std::to_string(test.param.burn_in);
    });

// Burn-in leaves out of the loss only positions whose state lacks history:
// in episodes of one step, each acted on from a cleared context, every
// window is [the step, padding, ...] and its one real position is a state
// the agent acts on, so it is trained (not burned in) and the network
// learns. Were it burned in, no position would count and nothing would
// change.
TEST(DrqnAgentTest, BurnInSparesWindowsThatStartFromAnEmptyContext) {
  const EnvSpec env = Spec();
  auto agent = MakeAgent(env, {{"replay", {std::string("episodic"), {}}},
                               {"context_length", {int64_t{1}, {}}},
                               {"burn_in", {int64_t{2}, {}}}});
  auto& dqn = dynamic_cast<rl::DqnAgent&>(*agent);
  const std::vector<float> before = test_support::OnlineValues(dqn);
  test_support::PlayFakeWorld(*agent, 100, {.rewarded_action = 1, .episode_length = 1});
  EXPECT_GT(dqn.updates(), 20);
  EXPECT_NE(test_support::OnlineValues(dqn), before);
}

// Episodic windows never cross an episode start; an acting window kept
// across episodes does: refused, naming the parameter.
TEST(DrqnParamsTest, EpisodicReplayWithAKeptContextIsRefused) {
  const PluginDescriptor d = Describe();
  const ParamSet p = ResolveParams(
      d.name, d.params, d.presets,
      {{"preset", {std::string("dtqn"), {}}},
       {"clear_context_on_reset", {false, {"x.toml", 3, 1}}}});
  try {
    rl::DqnConfig::FromParams(p);
    FAIL() << "accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("drqn.clear_context_on_reset"), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("x.toml:3:1"), std::string::npos) << e.what();
    EXPECT_FALSE(e.hint().empty());
  }
}

TEST(DrqnParamsTest, ActsOnWindowsAndIsEvaluatedAsItActsUnderEveryPreset) {
  const PluginDescriptor d = Describe();
  for (const char* preset : {"none", "paper-code", "dtqn", "tiny"}) {
    const ParamSet p =
        ResolveParams(d.name, d.params, d.presets, {{"preset", {std::string(preset), {}}}});
    EXPECT_EQ(p.GetString("acting"), "window") << preset;
    EXPECT_EQ(p.GetBool("eval_dropout"), p.GetBool("dropout_acting")) << preset;
  }
}

TEST(DrqnAgentTest, FrozenModeActsAsTrainingAndChangesNothing) {
  const EnvSpec env = Spec();
  const std::map<std::string, UserValue> user = {
      {"epsilon_start", {0.3, {}}}, {"epsilon_end", {0.3, {}}}, {"train_every", {int64_t{25}, {}}}};
  auto a = MakeAgent(env, user), b = MakeAgent(env, user);
  EXPECT_GT(test_support::CheckFrozenMode(dynamic_cast<rl::DqnAgent&>(*a),
                                          dynamic_cast<rl::DqnAgent&>(*b), 100, 60),
            0);
}

// Observations of a frozen phase never enter the replay, so they must not
// stay in the training acting window either: after the phase the agent acts
// as its twin that had no such phase (context kept across episodes here).
TEST(DrqnAgentTest, AFrozenPhaseLeavesTheTrainingWindowAsItWas) {
  const EnvSpec env = Spec();
  const std::map<std::string, UserValue> user = {{"clear_context_on_reset", {false, {}}},
                                                 {"epsilon_start", {0.0, {}}},
                                                 {"epsilon_end", {0.0, {}}}};
  auto a = MakeAgent(env, user), b = MakeAgent(env, user);
  Play(*a, 60);
  Play(*b, 60);
  a->SetMode(Agent::Mode::kFrozen);
  test_support::PlayFakeWorld(*a, 13, {.seed = 9});
  a->SetMode(Agent::Mode::kTrain);
  const std::vector<float> obs = test_support::RandomInputs(1, 4).front();
  a->Act(obs, StepInfo{});
  b->Act(obs, StepInfo{});
  ASSERT_FALSE(a->ActionValues().empty());
  EXPECT_EQ(std::vector<float>(a->ActionValues().begin(), a->ActionValues().end()),
            std::vector<float>(b->ActionValues().begin(), b->ActionValues().end()));
}

TEST(DrqnAgentTest, ReconfigureTakesPerPhaseValuesAndKeepsWhatWasLearned) {
  const EnvSpec env = Spec();
  auto agent = MakeAgent(env, {});
  const PluginDescriptor d = Describe();
  auto resolve = [&](std::map<std::string, UserValue> user) {
    user.insert({"hidden", {int64_t{16}, {}}});
    user.insert({"embed", {int64_t{16}, {}}});
    user.insert({"context_length", {int64_t{8}, {}}});
    user.insert({"batch_size", {int64_t{4}, {}}});
    user.insert({"min_replay", {int64_t{20}, {}}});
    user.insert({"clear_context_on_reset", {true, {}}});
    return ResolveParams(d.name, d.params, d.presets, user);
  };
  const ParamSet zero_lr = resolve({{"lr", {0.0, {}}},
                                    {"train_every", {int64_t{3}, {}}},
                                    {"epsilon_start", {0.5, {}}}});
  const ParamSet other = resolve({{"lr", {1e-3, {}}},
                                  {"train_every", {int64_t{2}, {}}},
                                  {"gamma", {0.5, {}}}});
  test_support::CheckReconfigure(dynamic_cast<rl::DqnAgent&>(*agent), zero_lr, other, 100);
}

// Resuming (Agent::SaveState / LoadState) over both acting rules and both
// cells. The context runs across episodes, and so does a carried state,
// which the state must hold.
TEST(DrqnStateTest, ResumesBitForBit) {
  const EnvSpec env = Spec();
  for (const auto& [acting, cell] : {std::pair{"window", "gru"}, std::pair{"carried", "gru"},
                                     std::pair{"carried", "lstm"}}) {
    SCOPED_TRACE(std::string(acting) + " " + cell);
    const std::map<std::string, UserValue> user = {{"acting", {std::string(acting), {}}},
                                                   {"cell", {std::string(cell), {}}},
                                                   {"clear_context_on_reset", {false, {}}},
                                                   {"burn_in", {int64_t{2}, {}}},
                                                   {"target_update_every", {int64_t{15}, {}}}};
    test_support::CheckResume(
        [&] { return MakeAgent(env, user); }, 4, 4,
        {.rewarded_action = 1, .other_reward = 0.0, .episode_length = 10, .truncate = true});
  }
}

TEST(DrqnStateTest, LoadStateRefusesTheStateOfAnotherNetwork) {
  const EnvSpec env = Spec();
  const auto saved = MakeAgent(env, {});
  Play(*saved, 30);
  const auto other = MakeAgent(env, {{"hidden", {int64_t{32}, {}}}});
  test_support::ExpectRefusesTheStateOf(
      *saved, *other,
      "tensor gru.weight_ih_l0 [48, 16] in the state, gru.weight_ih_l0 [96, 16] in this agent");
}

// The README's parameter table and preset listing are what `navlab
// describe drqn` prints, row for row.
TEST(DrqnParamsTest, ReadmeListsEveryParameterAndPreset) {
  test_support::ExpectReadmeDescribes(NAVLAB_PLUGIN_README, Describe());
}

}  // namespace
}  // namespace navlab::drqn
