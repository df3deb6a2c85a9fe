#include "navlab/rl/dqn.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string_view>
#include <tuple>
#include <utility>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "navlab/error.h"
#include "navlab/nn/adam.h"
#include "navlab/nn/helper_thread.h"
#include "navlab/safetensors.h"

namespace navlab::rl {

QNetwork::~QNetwork() = default;

void QNetwork::Act(const nn::ConstMatrixRef<float>& window, bool dropout,
                   Rng& rng, std::span<float> q) {
  const int n = static_cast<int>(window.rows());
  nn::MatrixMap<float> out = act_q_.Get(n, num_actions());
  Forward(window, 1, n, dropout, rng, out);
  for (int a = 0; a < num_actions(); ++a) q[static_cast<size_t>(a)] = out(n - 1, a);
}

void QNetwork::SaveActingState(StateWriter& out) const {
  (void)out;
  if (!acting_is_stateless()) {
    throw NotResumableError(
        "the network carries state between Act calls and does not implement "
        "SaveActingState/LoadActingState (navlab/rl/dqn.h)");
  }
}

void QNetwork::LoadActingState(const StateReader& in) {
  (void)in;
  if (!acting_is_stateless()) {
    throw NotResumableError(
        "the network carries state between Act calls and does not implement "
        "SaveActingState/LoadActingState (navlab/rl/dqn.h)");
  }
}

namespace {

ReplayMode ParseReplay(const std::string& s) {
  return s == "episodic" ? ReplayMode::kEpisodic : ReplayMode::kFlat;
}

int Int(const ParamSet& p, const char* name) {
  return static_cast<int>(p.GetInt(name));
}

// How many numbers `after` is past `before` (a network's forward pass draws
// a few: one per dropout layer).
int64_t CountDraws(Rng before, const Rng& after) {
  constexpr int64_t kMax = 1 << 20;
  for (int64_t n = 0; n < kMax; ++n) {
    if (before == after) return n;
    before.Next();
  }
  throw Error("DqnAgent: the target network's forward pass drew more than 2^20 random numbers");
}

// Every field of DqnConfig under its parameter's name, for the saved state.
constexpr auto kConfigFields = std::make_tuple(
    std::pair{"context_length", &DqnConfig::context_length},
    std::pair{"burn_in", &DqnConfig::burn_in},
    std::pair{"batch_size", &DqnConfig::batch_size},
    std::pair{"lr", &DqnConfig::lr},
    std::pair{"adam_eps", &DqnConfig::adam_eps},
    std::pair{"gamma", &DqnConfig::gamma},
    std::pair{"train_every", &DqnConfig::train_every},
    std::pair{"target_update_every", &DqnConfig::target_update_every},
    std::pair{"min_replay", &DqnConfig::min_replay},
    std::pair{"replay_capacity", &DqnConfig::replay_capacity},
    std::pair{"replay", &DqnConfig::replay},
    std::pair{"epsilon_schedule", &DqnConfig::epsilon_schedule},
    std::pair{"epsilon_start", &DqnConfig::epsilon_start},
    std::pair{"epsilon_end", &DqnConfig::epsilon_end},
    std::pair{"epsilon_decay", &DqnConfig::epsilon_decay},
    std::pair{"double_dqn", &DqnConfig::double_dqn},
    std::pair{"loss", &DqnConfig::loss},
    std::pair{"loss_reduction", &DqnConfig::loss_reduction},
    std::pair{"huber_delta", &DqnConfig::huber_delta},
    std::pair{"max_grad_norm", &DqnConfig::max_grad_norm},
    std::pair{"dropout_acting", &DqnConfig::dropout_acting},
    std::pair{"dropout_target", &DqnConfig::dropout_target},
    std::pair{"clear_context_on_reset", &DqnConfig::clear_context_on_reset},
    std::pair{"bootstrap_truncated", &DqnConfig::bootstrap_truncated},
    std::pair{"eval_epsilon", &DqnConfig::eval_epsilon},
    std::pair{"eval_dropout", &DqnConfig::eval_dropout},
    std::pair{"precision", &DqnConfig::precision});

// f(name, member pointer) for every field.
template <typename F>
void ForEachConfigField(F&& f) {
  std::apply([&](const auto&... field) { (f(field.first, field.second), ...); }, kConfigFields);
}

std::string ConfigEntry(std::string_view field) { return std::string("config.").append(field); }

// One line per tensor, "name [d0, d1, ...]", in the parameters' order.
std::string TensorLayout(const nn::ParameterList<float>& params) {
  std::string out;
  for (const nn::Parameter<float>* p : params) {
    out += fmt::format("{} [{}]\n", p->name, fmt::join(p->shape, ", "));
  }
  return out;
}

std::vector<std::string_view> Lines(std::string_view s) {
  std::vector<std::string_view> out;
  while (!s.empty()) {
    const size_t end = s.find('\n');
    out.push_back(s.substr(0, end));
    s.remove_prefix(end == std::string_view::npos ? s.size() : end + 1);
  }
  return out;
}

void PutValues(StateWriter& out, std::string_view prefix, const nn::ParameterList<float>& params) {
  for (const nn::Parameter<float>* p : params) {
    out.PutArray(std::string(prefix).append(p->name), p->value.data(),
                 static_cast<size_t>(p->value.size()));
  }
}

void GetValues(const StateReader& in, std::string_view prefix,
               const nn::ParameterList<float>& params) {
  for (nn::Parameter<float>* p : params) {
    in.GetArray(std::string(prefix).append(p->name), p->value.data(),
                static_cast<size_t>(p->value.size()));
  }
}

// The state's Adam moments under their entry names ("adam.m/<tensor>",
// "adam.v/<tensor>"), in the order SaveState writes them.
template <typename AdamT, typename F>
void ForEachMoment(AdamT& adam, const nn::ParameterList<float>& params, F&& f) {
  for (size_t k = 0; k < params.size(); ++k) {
    f("adam.m/" + params[k]->name, adam.first_moment(k));
    f("adam.v/" + params[k]->name, adam.second_moment(k));
  }
}

}  // namespace

DqnConfig DqnConfig::FromParams(const ParamSet& p) {
  DqnConfig c;
  c.context_length = Int(p, "context_length");
  c.burn_in = p.Has("burn_in") ? Int(p, "burn_in") : 0;
  c.batch_size = Int(p, "batch_size");
  c.lr = p.GetFloat("lr");
  c.adam_eps = p.GetFloat("adam_eps");
  c.gamma = p.GetFloat("gamma");
  c.train_every = Int(p, "train_every");
  c.target_update_every = Int(p, "target_update_every");
  c.min_replay = Int(p, "min_replay");
  c.replay_capacity = Int(p, "replay_capacity");
  c.replay = ParseReplay(p.GetString("replay"));
  c.epsilon_schedule = p.GetString("epsilon_schedule") == "linear"
                           ? EpsilonSchedule::kLinear
                           : EpsilonSchedule::kExponential;
  c.epsilon_start = p.GetFloat("epsilon_start");
  c.epsilon_end = p.GetFloat("epsilon_end");
  c.epsilon_decay = p.GetFloat("epsilon_decay");
  c.double_dqn = p.GetBool("double_dqn");
  c.loss = p.GetString("loss") == "huber" ? nn::LossKind::kHuber : nn::LossKind::kMse;
  c.loss_reduction =
      p.GetString("loss_reduction") == "mean" ? LossReduction::kMean : LossReduction::kSum;
  c.max_grad_norm = p.GetFloat("max_grad_norm");
  c.dropout_acting = p.GetBool("dropout_acting");
  c.dropout_target = p.GetBool("dropout_target");
  c.clear_context_on_reset = p.GetBool("clear_context_on_reset");
  c.bootstrap_truncated = p.GetBool("bootstrap_truncated");
  c.eval_epsilon = p.GetFloat("eval_epsilon");
  c.eval_dropout = p.GetBool("eval_dropout");
  c.precision = *nn::ParseGemmPrecision(p.GetString("precision"));
  if (c.replay == ReplayMode::kEpisodic && !c.clear_context_on_reset) {
    // the acting window would run over episode starts, and no training
    // window does: the positions after a start would act on inputs never
    // trained on. Name the key the user set.
    const char* key = !p.Where("clear_context_on_reset").Known() && p.Where("replay").Known()
                          ? "replay"
                          : "clear_context_on_reset";
    throw p.Invalid(key,
                    "replay = \"episodic\" with clear_context_on_reset = false: acting "
                    "windows would cross episode starts, which no episodic training "
                    "window does",
                    "set clear_context_on_reset = true, or replay = \"flat\" (whose "
                    "windows cross episode ends as the acting window does)");
  }
  if (c.replay_capacity < c.context_length + c.burn_in) {
    throw p.Invalid("replay_capacity", "is smaller than one training window",
                    fmt::format("make it at least context_length + burn_in = {}",
                                c.context_length + c.burn_in));
  }
  if (c.batch_size * (c.context_length + c.burn_in) > 50'000'000) {
    throw p.Invalid("batch_size", "times the window length exceeds 5e7 rows",
                    "use a smaller batch_size or context_length");
  }
  return c;
}

DqnConfig DqnConfig::WithPerPhaseFrom(const DqnConfig& o) const {
  DqnConfig c = *this;
  c.epsilon_schedule = o.epsilon_schedule;
  c.epsilon_start = o.epsilon_start;
  c.epsilon_end = o.epsilon_end;
  c.epsilon_decay = o.epsilon_decay;
  c.eval_epsilon = o.eval_epsilon;
  c.eval_dropout = o.eval_dropout;
  c.dropout_acting = o.dropout_acting;
  c.lr = o.lr;
  c.train_every = o.train_every;
  c.target_update_every = o.target_update_every;
  return c;
}

double DqnConfig::Epsilon(int64_t steps) const {
  const double t = static_cast<double>(steps);
  if (epsilon_schedule == EpsilonSchedule::kExponential) {
    return epsilon_end + (epsilon_start - epsilon_end) * std::exp(-t / epsilon_decay);
  }
  const double f = std::min(1.0, t / epsilon_decay);
  return epsilon_start + f * (epsilon_end - epsilon_start);
}

std::vector<ParamSpec> DqnParams() {
  std::vector<ParamSpec> s;
  s.push_back(IntParam("context_length", 45).Range(1, 4096).Unit("steps").Doc(
      "Length L of the observation window the network sees, in training and "
      "when acting."));
  s.push_back(IntParam("batch_size", 64).Range(1, 65536).Doc(
      "Windows per training batch."));
  s.push_back(FloatParam("lr", 1e-4).Range(0.0, 1.0).PerPhase().Doc("Adam learning rate."));
  s.push_back(FloatParam("adam_eps", 1e-8).Range(0.0, 1.0).Doc(
      "Adam's epsilon (PyTorch's default)."));
  s.push_back(FloatParam("gamma", 0.99).Range(0.0, 1.0).Doc("Discount factor."));
  s.push_back(IntParam("train_every", 21).Range(1, 1'000'000).Unit("env steps").PerPhase().Doc(
      "One Adam step every this many environment steps (the paper's code: 21)."));
  s.push_back(IntParam("target_update_every", 10001)
                  .Range(1, 1'000'000'000)
                  .Unit("env steps")
                  .PerPhase()
                  .Doc("The online network is copied into the target network "
                       "every this many environment steps."));
  s.push_back(IntParam("min_replay", 1000).Range(0, 100'000'000).Unit("transitions").Doc(
      "Random actions, no learning, until the replay holds more than this "
      "many transitions."));
  s.push_back(IntParam("replay_capacity", 50000)
                  .Range(1, 100'000'000)
                  .Unit("transitions")
                  .Doc("Replay memory size; the oldest transitions are evicted."));
  s.push_back(StringParam("replay", "flat")
                  .Choices({"flat", "episodic"})
                  .Doc("flat: windows at uniform offsets crossing episode ends "
                       "(paper code); episodic: windows inside one episode, "
                       "padded and masked (DTQN)."));
  s.push_back(StringParam("epsilon_schedule", "exponential")
                  .Choices({"exponential", "linear"})
                  .PerPhase()
                  .Doc("exponential: end + (start - end) exp(-t / decay) (paper "
                       "code); linear: start to end over decay steps (paper text)."));
  s.push_back(FloatParam("epsilon_start", 0.95).Range(0.0, 1.0).PerPhase().Doc(
      "Exploration rate at the first counted step."));
  s.push_back(FloatParam("epsilon_end", 0.05).Range(0.0, 1.0).PerPhase().Doc(
      "Exploration rate it decays to."));
  s.push_back(FloatParam("epsilon_decay", 10000).Min(1.0).Unit("env steps").PerPhase().Doc(
      "Time constant (exponential) or duration (linear) of the decay."));
  s.push_back(BoolParam("double_dqn", false).Doc(
      "Double DQN targets: the online network picks the next action, the "
      "target network values it."));
  s.push_back(StringParam("loss", "mse").Choices({"mse", "huber"}).Doc(
      "TD loss per position: squared error, or Huber with delta 1."));
  s.push_back(StringParam("loss_reduction", "sum")
                  .Choices({"sum", "mean"})
                  .Doc("sum: summed over the window's positions, averaged over "
                       "the batch (paper code); mean: averaged over all "
                       "positions."));
  s.push_back(FloatParam("max_grad_norm", 0.0).Min(0.0).Doc(
      "Clip the global gradient norm to this value; 0 disables clipping."));
  s.push_back(BoolParam("dropout_acting", true).PerPhase().Doc(
      "Dropout stays on when acting in training and frozen mode (the paper "
      "code never calls eval()); evaluation mode follows eval_dropout "
      "instead."));
  s.push_back(BoolParam("dropout_target", true).Doc(
      "Dropout is on in the target network's forward pass (paper code)."));
  s.push_back(BoolParam("clear_context_on_reset", false).Doc(
      "Empty the acting window (and recurrent state) at each episode start; "
      "the paper code keeps the last L observations across episodes. Must "
      "be true with replay = \"episodic\", whose windows never cross "
      "episode starts."));
  s.push_back(BoolParam("bootstrap_truncated", true).Doc(
      "A time-limit truncation bootstraps from the next observation; false "
      "treats it as terminal. (The paper code's maze reports time-outs as "
      "terminated, so this only matters for truncating environments.)"));
  s.push_back(FloatParam("eval_epsilon", 0.0).Range(0.0, 1.0).PerPhase().Doc(
      "Exploration rate in evaluation mode (navlab eval); 0 is greedy. A "
      "small value (0.05, as in Atari evaluations) breaks the loops a "
      "deterministic policy can fall into."));
  s.push_back(BoolParam("eval_dropout", true).PerPhase().Doc(
      "Dropout on in evaluation mode. The default and every preset give it "
      "dropout_acting's value, so an agent is judged in the dropout mode it "
      "acted in while training; set it apart to evaluate otherwise."));
  s.push_back(StringParam("precision", "fp32")
                  .Choices({"fp32", "bf16"})
                  .Doc("Matrix products of the network, in acting and training: fp32, or "
                       "bf16 (experimental: operands rounded to bfloat16, float sums; "
                       "products about twice as fast on CPUs with AVX512_BF16, a DTQN training step ~1.4x; "
                       "docs/PERFORMANCE.md has its accuracy check). Weights, "
                       "gradients and Adam stay float."));
  return s;
}

std::map<std::string, ParamValue> PaperCodeTraining() {
  return {
      {"context_length", int64_t{45}},
      {"batch_size", int64_t{64}},
      {"lr", 1e-4},
      {"gamma", 0.99},
      {"train_every", int64_t{21}},
      {"target_update_every", int64_t{10001}},
      {"min_replay", int64_t{1000}},
      {"replay_capacity", int64_t{50000}},
      {"replay", std::string("flat")},
      {"epsilon_schedule", std::string("exponential")},
      {"epsilon_start", 0.95},
      {"epsilon_end", 0.05},
      {"epsilon_decay", 10000.0},
      {"double_dqn", false},
      {"loss", std::string("mse")},
      {"loss_reduction", std::string("sum")},
      {"max_grad_norm", 0.0},
      {"dropout_acting", true},
      {"dropout_target", true},
      {"eval_dropout", true},
      {"clear_context_on_reset", false},
      {"bootstrap_truncated", false},
      {"precision", std::string("fp32")},
  };
}

std::map<std::string, ParamValue> DtqnTraining() {
  return {
      {"context_length", int64_t{50}},
      {"batch_size", int64_t{32}},
      {"lr", 3e-4},
      {"train_every", int64_t{1}},
      {"target_update_every", int64_t{10000}},
      {"replay", std::string("episodic")},
      {"epsilon_schedule", std::string("linear")},
      {"double_dqn", true},
      {"loss_reduction", std::string("mean")},
      {"max_grad_norm", 1.0},
      {"dropout_acting", false},
      {"dropout_target", false},
      {"eval_dropout", false},
      {"clear_context_on_reset", true},
      {"bootstrap_truncated", true},
  };
}

std::map<std::string, ParamValue> TinyTraining() {
  return {
      {"context_length", int64_t{8}},
      {"batch_size", int64_t{8}},
      {"min_replay", int64_t{100}},
      {"train_every", int64_t{4}},
      {"target_update_every", int64_t{200}},
      {"replay_capacity", int64_t{5000}},
      {"epsilon_decay", 500.0},
      {"lr", 1e-3},
      {"clear_context_on_reset", true},
  };
}

struct DqnAgent::Optimizer {
  nn::Adam<float> adam;
};

DqnAgent::DqnAgent(std::string plugin, const DqnConfig& config,
                   const AgentContext& context, const NetworkFactory& make_network)
    : plugin_(std::move(plugin)),
      config_(config),
      obs_dim_(context.observation.size()),
      num_actions_(context.env != nullptr ? context.env->num_actions : 0),
      replay_(config.replay_capacity, std::max(1, context.observation.size())),
      explore_rng_(context.exploration_seed),
      dropout_rng_(DeriveSeed(context.seed, "dropout")),
      replay_rng_(DeriveSeed(context.seed, "replay")) {
  if (num_actions_ < 1 || obs_dim_ < 1) {
    throw PluginError(plugin_ + ": needs an environment with actions and a non-empty observation");
  }
  Rng init(DeriveSeed(context.seed, "init"));
  online_ = make_network(init);
  Rng unused(0);
  target_ = make_network(unused);
  if (online_->num_actions() != num_actions_) {
    throw PluginError(plugin_ + ": the network's action count differs from the environment's");
  }
  online_params_ = online_->Parameters();
  target_params_ = target_->Parameters();
  nn::CopyValues(online_params_, target_params_);
  optimizer_.reset(new Optimizer{nn::Adam<float>(
      online_params_, {.lr = config_.lr, .eps = config_.adam_eps,
                       .max_grad_norm = config_.max_grad_norm})});
  window_.setZero(config_.window_length(), obs_dim_);
  q_.assign(static_cast<size_t>(num_actions_), 0.0f);
  if (context.num_threads >= 2) helper_ = std::make_unique<nn::HelperThread>();
}

DqnAgent::~DqnAgent() = default;

void DqnAgent::BeginEpisode(int episode) {
  (void)episode;
  episode_loss_sum_ = 0.0;
  episode_updates_ = 0;
  if (config_.clear_context_on_reset) {
    window_size_ = 0;
    online_->ResetActingState();
  }
  if (mode_ == Mode::kTrain) replay_.EndEpisode();
}

void DqnAgent::SetMode(Mode mode) {
  if (mode == mode_) return;
  if (mode_ == Mode::kTrain) {
    train_window_ = window_;
    train_window_size_ = window_size_;
  } else if (mode == Mode::kTrain) {
    window_ = train_window_;
    window_size_ = train_window_size_;
  }
  mode_ = mode;
}

void DqnAgent::Reconfigure(const ParamSet& params) {
  const DqnConfig next = DqnConfig::FromParams(params);
  if (!(config_.WithPerPhaseFrom(next) == next)) {
    throw Error(fmt::format(
        "{}: Reconfigure got a new value of a training parameter that is not per-phase "
        "(only the epsilon schedule, eval_epsilon, eval_dropout, dropout_acting, lr, "
        "train_every and target_update_every may change between phases)",
        plugin_));
  }
  config_ = next;
  optimizer_->adam.set_lr(config_.lr);
}

double DqnAgent::learning_rate() const { return optimizer_->adam.options().lr; }

int DqnAgent::Greedy() const {
  int best = 0;
  for (int a = 1; a < num_actions_; ++a) {
    if (q_[static_cast<size_t>(a)] > q_[static_cast<size_t>(best)]) best = a;
  }
  return best;
}

int DqnAgent::Act(std::span<const float> observation, const StepInfo& info) {
  (void)info;
  const nn::ScopedGemmPrecision precision(config_.precision);
  context_started_ = window_size_ == 0;
  // slide the window: drop the oldest row when full
  const int L = config_.window_length();
  if (window_size_ == L) {
    for (int i = 1; i < L; ++i) window_.row(i - 1) = window_.row(i);
    --window_size_;
  }
  std::copy(observation.begin(), observation.end(), window_.row(window_size_).data());
  ++window_size_;
  const auto window = window_.topRows(window_size_);

  q_valid_ = false;
  if (mode_ == Mode::kEval) {
    online_->Act(window, config_.eval_dropout, dropout_rng_, q_);
    q_valid_ = true;
    if (config_.eval_epsilon > 0.0 && explore_rng_.Uniform() < config_.eval_epsilon) {
      return static_cast<int>(explore_rng_.UniformInt(static_cast<uint64_t>(num_actions_)));
    }
    return Greedy();
  }
  step_counted_ = replay_.size() > config_.min_replay;
  const double eps = step_counted_ ? config_.Epsilon(steps_) : 1.0;
  const bool explore = explore_rng_.Uniform() < eps;
  if (!explore || !online_->acting_is_stateless()) {
    online_->Act(window, config_.dropout_acting, dropout_rng_, q_);
    q_valid_ = true;
  }
  if (explore) {
    return static_cast<int>(explore_rng_.UniformInt(static_cast<uint64_t>(num_actions_)));
  }
  return Greedy();
}

void DqnAgent::Observe(const Transition& transition) {
  if (mode_ != Mode::kTrain) return;
  replay_.Add(transition, context_started_);
  if (!step_counted_) return;
  if (steps_since_train_ >= config_.train_every &&
      replay_.CanSample(config_.replay, config_.window_length())) {
    episode_loss_sum_ += TrainStep();
    ++episode_updates_;
    steps_since_train_ = 0;
  }
  if (steps_since_target_ >= config_.target_update_every) {
    nn::CopyValues(online_params_, target_params_);
    steps_since_target_ = 0;
  }
  ++steps_since_train_;
  ++steps_since_target_;
  ++steps_;
}

void DqnAgent::EndEpisode() {
  if (mode_ == Mode::kTrain) replay_.EndEpisode();
}

double DqnAgent::TrainStep() {
  const nn::ScopedGemmPrecision precision(config_.precision);
  const int B = config_.batch_size;
  const int L = config_.window_length();
  const int A = num_actions_;
  const Eigen::Index n = static_cast<Eigen::Index>(B) * L;
  replay_.Sample(config_.replay, B, L, config_.bootstrap_truncated, replay_rng_, batch_);
  q_batch_.resize(n, A);
  q_next_.resize(n, A);
  dq_.resize(n, A);

  // Targets first: the online network's Forward below must be the last one
  // before its Backward. With a helper thread the target network's pass
  // runs there, at the same time as the online network's, on a copy of
  // dropout_rng_, which this thread advances past the numbers that pass
  // draws. So both threads draw what one thread would, in the same order,
  // and the bits do not depend on the number of threads. That count is
  // measured on the first step (run on this thread) and checked on every
  // later one.
  bool target_running = false;
  Rng online_rng;
  if (helper_ != nullptr && target_draws_ >= 0) {
    target_rng_ = dropout_rng_;
    dropout_rng_.Discard(static_cast<uint64_t>(target_draws_));
    online_rng = dropout_rng_;
    helper_->Start([](void* self) {
      auto* agent = static_cast<DqnAgent*>(self);
      agent->TargetForward(agent->target_rng_);
    }, this);
    target_running = true;
  } else if (helper_ != nullptr) {
    const Rng before = dropout_rng_;
    TargetForward(dropout_rng_);
    target_draws_ = CountDraws(before, dropout_rng_);
  } else {
    TargetForward(dropout_rng_);
  }
  try {
    if (config_.double_dqn) {
      q_next_online_.resize(n, A);
      online_->Forward(batch_.next_obs, B, L, config_.dropout_target, dropout_rng_,
                       q_next_online_);
    }
    online_->Forward(batch_.obs, B, L, true, dropout_rng_, q_batch_);
  } catch (...) {
    if (target_running) helper_->WaitQuietly();
    throw;
  }
  if (target_running) {
    helper_->Wait();
    if (!(target_rng_ == online_rng)) {
      throw Error(fmt::format("{}: the target network's forward pass drew a different count "
                              "of random numbers from the first training step's ({}); with "
                              "num_threads >= 2 it must draw the same count on every step",
                              plugin_, target_draws_));
    }
  }

  error_.resize(static_cast<size_t>(n));
  weight_.resize(static_cast<size_t>(n));
  grad_.resize(static_cast<size_t>(n));
  double valid = 0.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const size_t k = static_cast<size_t>(i);
    // burn-in warms up a state that lacks the history before the window;
    // a window whose first step was acted on from an empty context lacks
    // none, and its first positions are states the agent acts on
    const bool counted =
        batch_.mask[k] > 0.0f &&
        ((i % L) >= config_.burn_in || batch_.starts_context[static_cast<size_t>(i / L)] != 0);
    weight_[k] = counted ? 1.0f : 0.0f;
    valid += counted ? 1.0 : 0.0;
    float next = 0.0f;
    if (config_.double_dqn) {
      Eigen::Index best;
      q_next_online_.row(i).maxCoeff(&best);
      next = q_next_(i, best);
    } else {
      next = q_next_.row(i).maxCoeff();
    }
    const float y = batch_.reward[k] + static_cast<float>(config_.gamma) *
                                           batch_.bootstrap[k] * next;
    error_[k] = q_batch_(i, batch_.action[k]) - y;
  }
  const float scale = config_.loss_reduction == LossReduction::kSum
                          ? 1.0f / static_cast<float>(B)
                          : 1.0f / static_cast<float>(std::max(1.0, valid));
  for (float& w : weight_) w *= scale;
  const float loss = nn::WeightedLoss(config_.loss, error_.data(), weight_.data(),
                                      static_cast<int>(n), grad_.data(),
                                      static_cast<float>(config_.huber_delta));
  dq_.setZero();
  for (Eigen::Index i = 0; i < n; ++i) {
    const size_t k = static_cast<size_t>(i);
    dq_(i, batch_.action[k]) = grad_[k];
  }
  nn::ZeroGrad(online_params_);
  {
    // the layers' weight gradients on the helper, their input gradients here
    const nn::ScopedHelper helper(helper_.get());
    online_->Backward(dq_);
  }
  optimizer_->adam.Step();
  ++updates_;
  return static_cast<double>(loss);
}

void DqnAgent::TargetForward(Rng& rng) {
  target_->Forward(batch_.next_obs, config_.batch_size,
                   config_.window_length(), config_.dropout_target, rng,
                   q_next_);
}

void DqnAgent::SetRecorder(InternalsRecorder* recorder) {
  online_->set_recorder(recorder);
}

std::span<const float> DqnAgent::ActionValues() const {
  if (!q_valid_) return {};
  return q_;
}

std::vector<std::string> DqnAgent::MetricNames() const {
  return {"epsilon", "loss", "updates"};
}

void DqnAgent::Metrics(std::span<double> out) const {
  out[0] = mode_ == Mode::kEval ? config_.eval_epsilon : epsilon();
  out[1] = episode_updates_ > 0 ? episode_loss_sum_ / episode_updates_
                                : std::numeric_limits<double>::quiet_NaN();
  out[2] = static_cast<double>(episode_updates_);
}

void DqnAgent::Save(const std::filesystem::path& dir) const {
  std::vector<safetensors::TensorView> tensors;
  for (const nn::Parameter<float>* p : online_params_) {
    tensors.push_back({p->name, p->shape,
                       std::span<const float>(p->value.data(),
                                              static_cast<size_t>(p->value.size()))});
  }
  safetensors::Write(dir / "model.safetensors", tensors,
                     {{"format", "pt"},
                      {"navlab.plugin", plugin_},
                      {"navlab.obs_dim", std::to_string(obs_dim_)},
                      {"navlab.num_actions", std::to_string(num_actions_)},
                      {"navlab.env_steps", std::to_string(steps_)},
                      {"navlab.updates", std::to_string(updates_)}});
}

// The state's scalar entries, by name, in their order: SaveState and
// LoadState walk the same list.
template <typename Self, typename F>
void DqnAgent::ForEachStateScalar(Self& self, F&& f) {
  f("q_valid", self.q_valid_);
  f("step_counted", self.step_counted_);
  f("context_started", self.context_started_);
  f("steps", self.steps_);
  f("updates", self.updates_);
  f("steps_since_train", self.steps_since_train_);
  f("steps_since_target", self.steps_since_target_);
  f("episode_loss_sum", self.episode_loss_sum_);
  f("episode_updates", self.episode_updates_);
}

void DqnAgent::SaveState(StateWriter& out) const {
  // first, so that a network that cannot save its acting state fails
  // before anything is written
  online_->SaveActingState(out);
  ForEachConfigField(
      [&](const char* name, auto field) { out.Put(ConfigEntry(name), config_.*field); });
  out.PutString("tensors", TensorLayout(online_params_));
  PutValues(out, "online/", online_params_);
  PutValues(out, "target/", target_params_);
  const nn::Adam<float>& adam = optimizer_->adam;
  ForEachMoment(adam, online_params_, [&](const std::string& name, const auto& moment) {
    out.PutArray(name, moment.data(), static_cast<size_t>(moment.size()));
  });
  out.Put("adam.steps", adam.steps());
  replay_.Save(out, "replay.");
  out.PutRng("rng.explore", explore_rng_);
  out.PutRng("rng.dropout", dropout_rng_);
  out.PutRng("rng.replay", replay_rng_);
  // Not saved: target_rng_, a copy of dropout_rng_ made before each use, and
  // target_draws_, which a resumed agent with a helper thread measures again
  // on its first training step (on one thread: the same bits). So the state
  // does not depend on the thread count either.
  out.Put("mode", mode_);
  out.PutArray("window", window_.data(), static_cast<size_t>(window_.size()));
  out.Put("window_size", window_size_);
  out.PutArray("train_window", train_window_.data(), static_cast<size_t>(train_window_.size()));
  out.Put("train_window_size", train_window_size_);
  out.PutVector("q", q_);
  ForEachStateScalar(*this, [&](const char* name, const auto& value) { out.Put(name, value); });
}

void DqnAgent::LoadState(const StateReader& in) {
  const std::string hint =
      "\n  hint: resume with the experiment file (and build) that started the run";
  // The refusals first, before anything changes. The per-phase training
  // parameters are the saved agent's (those of the phase it was saved in);
  // every other one must be this agent's.
  DqnConfig saved = config_;
  ForEachConfigField(
      [&](const char* name, auto field) { in.Get(ConfigEntry(name), saved.*field); });
  const DqnConfig kept = config_.WithPerPhaseFrom(saved);
  if (!(kept == saved)) {
    std::vector<std::string> differing;
    ForEachConfigField([&](const char* name, auto field) {
      if (!(kept.*field == saved.*field)) differing.emplace_back(name);
    });
    throw Error(fmt::format("{}: the state was saved by a {} agent with other training "
                            "parameters ({} differ){}",
                            in.source(), plugin_, fmt::join(differing, ", "), hint));
  }
  const std::string layout = TensorLayout(online_params_);
  const std::string& saved_layout = in.Bytes("tensors");
  if (saved_layout != layout) {
    const auto ours = Lines(layout), theirs = Lines(saved_layout);
    std::string what =
        fmt::format("{} tensors in the state, {} in this agent", theirs.size(), ours.size());
    for (size_t k = 0; k < std::min(ours.size(), theirs.size()); ++k) {
      if (ours[k] != theirs[k]) {
        what = fmt::format("tensor {} in the state, {} in this agent", theirs[k], ours[k]);
        break;
      }
    }
    throw Error(fmt::format("{}: the state holds another {} network ({}): it was saved "
                            "with other network parameters{}",
                            in.source(), plugin_, what, hint));
  }
  const Mode mode = in.Get<Mode>("mode");
  if (mode != Mode::kTrain && mode != Mode::kEval && mode != Mode::kFrozen) {
    throw Error(fmt::format("{}: entry `mode` holds no mode{}", in.source(), hint));
  }
  const int L = config_.window_length();
  const int window_size = in.Get<int>("window_size");
  const int train_window_size = in.Get<int>("train_window_size");
  if (window_size < 0 || window_size > L || train_window_size < 0 || train_window_size > L) {
    throw Error(fmt::format("{}: the acting window holds more than {} observations{}",
                            in.source(), L, hint));
  }
  replay_.Load(in, "replay.");

  GetValues(in, "online/", online_params_);
  GetValues(in, "target/", target_params_);
  nn::Adam<float>& adam = optimizer_->adam;
  ForEachMoment(adam, online_params_, [&](const std::string& name, auto& moment) {
    in.GetArray(name, moment.data(), static_cast<size_t>(moment.size()));
  });
  adam.set_steps(in.Get<long>("adam.steps"));
  in.GetRng("rng.explore", explore_rng_);
  in.GetRng("rng.dropout", dropout_rng_);
  in.GetRng("rng.replay", replay_rng_);
  mode_ = mode;
  in.GetArray("window", window_.data(), static_cast<size_t>(window_.size()));
  window_size_ = window_size;
  // empty until the agent first left training mode
  if (in.Bytes("train_window").empty()) {
    train_window_.resize(0, 0);
  } else {
    train_window_.resize(L, obs_dim_);
  }
  in.GetArray("train_window", train_window_.data(), static_cast<size_t>(train_window_.size()));
  train_window_size_ = train_window_size;
  in.GetArray("q", q_.data(), q_.size());
  ForEachStateScalar(*this, [&](const char* name, auto& value) { in.Get(name, value); });
  target_draws_ = -1;
  config_ = saved;
  adam.set_lr(config_.lr);
  online_->LoadActingState(in);
}

void DqnAgent::Load(const std::filesystem::path& dir) {
  // Read checks the file's structure and checksum; the rest is checked here,
  // all before a weight changes: a refused file leaves the agent as it was.
  const safetensors::File file = safetensors::File::Read(dir / "model.safetensors");
  file.ExpectMetadata("navlab.plugin", plugin_, "agent plugin that saved it");
  file.ExpectMetadata("navlab.obs_dim", std::to_string(obs_dim_),
                      "observation size");
  file.ExpectMetadata("navlab.num_actions", std::to_string(num_actions_),
                      "number of actions");
  std::vector<std::string> names;
  for (const nn::Parameter<float>* p : online_params_) names.push_back(p->name);
  file.ExpectNames(names);
  for (const nn::Parameter<float>* p : online_params_) {
    file.ExpectShape(p->name, p->shape);
    file.ExpectFinite(p->name);
  }
  for (nn::Parameter<float>* p : online_params_) {
    file.CopyTo(p->name, p->shape,
                std::span<float>(p->value.data(), static_cast<size_t>(p->value.size())));
  }
  nn::CopyValues(online_params_, target_params_);
}

}  // namespace navlab::rl
