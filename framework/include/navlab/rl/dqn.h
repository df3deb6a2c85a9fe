// The deep Q-learning loop shared by every sequence-model agent (dtqn, drqn,
// framestack_dqn): epsilon-greedy acting over a context window, replay of
// windows, per-position TD targets from a target network, Adam.
//
// An agent plugin supplies only its network (a QNetwork) and its network
// parameters; DqnParams() are the training parameters every such plugin
// declares, so that a comparison changes the network and nothing else.
//
// One environment step in training mode, as the paper's code orders it:
//   Act:     append o_t to the context; epsilon-greedy on Q(context)[last]
//   Observe: store (o_t, a_t, r, o_{t+1}, terminated, truncated);
//            every `train_every` steps: one Adam step on a sampled batch;
//            every `target_update_every` steps: copy online -> target.
// Until the replay holds more than `min_replay` transitions the agent acts
// uniformly at random and these steps count neither for epsilon nor for the
// training and target counters (the paper code's pre-fill).
//
// The agent acts on the kind of input it is trained on: the acting window
// holds the last context_length + burn_in observations, as long as a
// training window, and is cleared at episode starts with
// clear_context_on_reset, which episodic replay (windows inside one
// episode) requires (DqnConfig::FromParams refuses it otherwise; flat
// replay crosses episode ends, so either setting matches). A window whose
// first step was acted on from an empty context keeps its burn-in positions
// in the loss. So the Q-values an agent acts on are those of a trained
// position of a window the replay builds, from the same (zero) initial
// state; a network that carries state between Act calls (drqn's
// acting = "carried") is the documented exception.
#ifndef NAVLAB_RL_DQN_H_
#define NAVLAB_RL_DQN_H_

#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "navlab/agent.h"
#include "navlab/export.h"
#include "navlab/internals.h"
#include "navlab/nn/gemm.h"
#include "navlab/nn/loss.h"
#include "navlab/nn/tensor.h"
#include "navlab/params.h"
#include "navlab/plugin.h"
#include "navlab/random.h"
#include "navlab/rl/replay.h"

namespace navlab::nn {
class HelperThread;
}  // namespace navlab::nn

namespace navlab::rl {

// A network mapping sequences of observations to a Q-value per action at
// every position.
class NAVLAB_API QNetwork {
 public:
  virtual ~QNetwork();

  virtual int num_actions() const = 0;

  // obs: [batch*length, obs_dim] batch-major -> q: [batch*length, actions].
  // Position t of a sequence may depend only on positions <= t. Keeps what
  // Backward needs. `dropout` switches every dropout layer; its masks are
  // drawn from `rng`.
  virtual void Forward(const nn::ConstMatrixRef<float>& obs, int batch,
                       int length, bool dropout, Rng& rng,
                       nn::MatrixRef<float> q) = 0;

  // dq: [batch*length, actions], the loss gradient for the last Forward.
  // Accumulates into the parameters' gradients.
  virtual void Backward(const nn::ConstMatrixRef<float>& dq) = 0;

  // Every trainable tensor, in a fixed order, with checkpoint names.
  virtual nn::ParameterList<float> Parameters() = 0;

  // Acting: the Q-values for the newest observation of `window` ([n,
  // obs_dim], oldest first). The default runs Forward over the window and
  // returns its last row.
  virtual void Act(const nn::ConstMatrixRef<float>& window, bool dropout,
                   Rng& rng, std::span<float> q);

  // Forget any state carried between Act calls (a recurrent hidden state).
  virtual void ResetActingState() {}

  // True if Act depends only on its window (then a step acted at random
  // need not call Act). A network carrying a hidden state returns false.
  virtual bool acting_is_stateless() const { return true; }

  // Resuming a trial (navlab/state.h): the state carried between Act calls
  // (what ResetActingState clears), in entries named "network.*" (the
  // agent's own names never start so). Parameters are saved by the agent.
  // The defaults save nothing for a network whose acting is stateless and
  // throw NotResumableError for any other, which must override both.
  virtual void SaveActingState(StateWriter& out) const;
  virtual void LoadActingState(const StateReader& in);

  // Introspection (navlab/internals.h): the recorder Act reports to, or null
  // (the default). DqnAgent::SetRecorder sets it on the online network. An
  // Act that supports it reports the internals of the pass it computes q
  // from, and changes nothing else (draws, arithmetic); the default Act and
  // Forward report nothing.
  void set_recorder(InternalsRecorder* recorder) { recorder_ = recorder; }
  InternalsRecorder* recorder() const { return recorder_; }

 private:
  nn::Workspace<float> act_q_;
  InternalsRecorder* recorder_ = nullptr;
};

enum class EpsilonSchedule { kExponential, kLinear };
enum class LossReduction { kSum, kMean };

// The training settings, read from the parameters DqnParams() declares.
struct NAVLAB_API DqnConfig {
  int context_length = 45;
  int burn_in = 0;  // leading positions of a training window kept out of the loss
  int batch_size = 64;
  double lr = 1e-4;
  double adam_eps = 1e-8;
  double gamma = 0.99;
  int train_every = 21;
  int target_update_every = 10001;
  int min_replay = 1000;
  int replay_capacity = 50000;
  ReplayMode replay = ReplayMode::kFlat;
  EpsilonSchedule epsilon_schedule = EpsilonSchedule::kExponential;
  double epsilon_start = 0.95;
  double epsilon_end = 0.05;
  double epsilon_decay = 10000;
  bool double_dqn = false;
  nn::LossKind loss = nn::LossKind::kMse;
  LossReduction loss_reduction = LossReduction::kSum;
  double huber_delta = 1.0;
  double max_grad_norm = 0.0;
  bool dropout_acting = true;
  bool dropout_target = true;
  bool clear_context_on_reset = false;
  bool bootstrap_truncated = true;
  // evaluation mode (navlab eval): exploration rate and dropout
  double eval_epsilon = 0.0;
  bool eval_dropout = true;
  // precision of the networks' matrix products (acting and training)
  nn::GemmPrecision precision = nn::GemmPrecision::kFp32;

  // Reads the parameters and refuses combinations under which the agent
  // would act on inputs no training window holds (ConfigError naming the
  // parameter).
  static DqnConfig FromParams(const ParamSet& params);
  // Epsilon after `steps` counted environment steps.
  double Epsilon(int64_t steps) const;
  // Observations in a training window, and so in the acting window.
  int window_length() const { return context_length + burn_in; }
  // This config with the per-phase fields (those DqnParams() marks
  // PerPhase()) taken from `other`.
  DqnConfig WithPerPhaseFrom(const DqnConfig& other) const;

  bool operator==(const DqnConfig&) const = default;
};

// The training parameters (shared by every DQN agent plugin), with the
// published code's values as defaults.
NAVLAB_API std::vector<ParamSpec> DqnParams();
// Training-parameter values of the presets every DQN plugin offers:
// "paper-code" (the published code of Eggen & Struemke) and "dtqn"
// (Esslinger et al. 2022). Plugins add their network's values.
NAVLAB_API std::map<std::string, ParamValue> PaperCodeTraining();
NAVLAB_API std::map<std::string, ParamValue> DtqnTraining();
// The training half of every DQN plugin's "tiny" preset: short schedules
// that learn within the first episodes (smoke runs, the conformance suite).
NAVLAB_API std::map<std::string, ParamValue> TinyTraining();

class NAVLAB_API DqnAgent : public Agent {
 public:
  using NetworkFactory = std::function<std::unique_ptr<QNetwork>(Rng& init)>;

  // Builds the online network from DeriveSeed(context.seed, "init") and a
  // target copy. `plugin` names the agent in messages and checkpoints.
  DqnAgent(std::string plugin, const DqnConfig& config,
           const AgentContext& context, const NetworkFactory& make_network);
  ~DqnAgent() override;

  void BeginEpisode(int episode) override;
  int Act(std::span<const float> observation, const StepInfo& info) override;
  void Observe(const Transition& transition) override;
  void EndEpisode() override;
  // kFrozen acts as kTrain does (the same epsilon, dropout and pre-fill
  // rule) and changes nothing: no replay write, no update, no counter.
  // Leaving kTrain sets the training acting window aside and returning
  // restores it, so the observations of evaluation or frozen episodes,
  // which never enter the replay, never enter a training window either.
  void SetMode(Mode mode) override;
  // Takes the per-phase training parameters (DqnParams()' PerPhase() ones:
  // schedules, exploration, dropout when acting, lr, train and target
  // intervals) from `params`; networks, Adam's moments, replay and counters
  // carry on. Throws if another training parameter differs.
  void Reconfigure(const ParamSet& params) override;
  std::span<const float> ActionValues() const override;
  // Hands `recorder` to the online network (QNetwork::set_recorder), which
  // reports from every Act that computes Q-values: every step in kEval; in
  // kTrain and kFrozen the exploratory steps of a stateless network compute
  // none.
  void SetRecorder(InternalsRecorder* recorder) override;
  std::vector<std::string> MetricNames() const override;
  void Metrics(std::span<double> out) const override;
  // model.safetensors: the online network's tensors under their names, and
  // metadata naming the plugin, the observation size and the action count.
  void Save(const std::filesystem::path& dir) const override;
  // Loads model.safetensors into both networks after checking it: a regular
  // file, whole, its checksum if recorded, the recorded plugin, observation
  // size and action count (where recorded) equal to this agent's, exactly the
  // network's tensors with their shapes, every value finite. Throws
  // navlab::UsageError (exit code 2) naming the file and what differs; the
  // agent is unchanged then.
  void Load(const std::filesystem::path& dir) override;
  // Everything: both networks' parameters, Adam's moments and step count,
  // the replay, every random stream, the counters, the acting windows and
  // mode, the per-phase training parameters in force, the episode's metrics
  // and the online network's acting state. LoadState takes back the mode
  // and the per-phase parameters too, whatever SetMode and Reconfigure did
  // before, and refuses (Error naming the state, before changing anything)
  // a state of another network layout or of other training parameters.
  void SaveState(StateWriter& out) const override;
  void LoadState(const StateReader& in) override;

  const DqnConfig& config() const { return config_; }
  QNetwork& online() { return *online_; }
  int64_t env_steps() const { return steps_; }  // counted (post pre-fill)
  int64_t updates() const { return updates_; }
  double epsilon() const { return config_.Epsilon(steps_); }
  double learning_rate() const;
  // One training step on a fresh batch; returns the loss. Exposed for the
  // benchmark and the tests.
  double TrainStep();
  const ReplayBuffer& replay() const { return replay_; }

 private:
  int Greedy() const;
  // Calls f(name, field) for each scalar field of the state, const or not
  // as `self` is, so that SaveState and LoadState walk one list.
  template <typename Self, typename F>
  static void ForEachStateScalar(Self& self, F&& f);

  std::string plugin_;
  DqnConfig config_;
  int obs_dim_;
  int num_actions_;
  std::unique_ptr<QNetwork> online_;
  std::unique_ptr<QNetwork> target_;
  nn::ParameterList<float> online_params_;
  nn::ParameterList<float> target_params_;
  struct Optimizer;
  std::unique_ptr<Optimizer> optimizer_;
  // TrainStep's forward pass of the target network on the batch's next
  // observations, drawing from `rng`, into q_next_.
  void TargetForward(Rng& rng);
  ReplayBuffer replay_;
  Rng explore_rng_;
  Rng dropout_rng_;
  Rng replay_rng_;
  Mode mode_ = Mode::kTrain;

  // acting
  nn::Matrix<float> window_;  // [window_length(), obs_dim], oldest first
  int window_size_ = 0;
  // the training acting window while the agent is in another mode
  nn::Matrix<float> train_window_;
  int train_window_size_ = 0;
  std::vector<float> q_;
  bool q_valid_ = false;
  bool step_counted_ = false;  // the last Act was after the pre-fill
  bool context_started_ = false;  // the last Act began with an empty window

  // counters, as the paper's code keeps them
  int64_t steps_ = 0;
  int64_t updates_ = 0;
  int steps_since_train_ = 0;
  int steps_since_target_ = 0;

  // training buffers
  SequenceBatch batch_;
  nn::Matrix<float> q_batch_, q_next_, q_next_online_, dq_;
  std::vector<float> error_, weight_, grad_;

  // with num_threads >= 2, a helper thread (TrainStep: the target network's
  // forward pass, and the weight gradients of the backward pass); the
  // numbers the target network's pass draws from dropout_rng_ (measured on
  // the first step, checked on every later one) and its copy of dropout_rng_
  int64_t target_draws_ = -1;
  Rng target_rng_;

  // per-episode metrics
  double episode_loss_sum_ = 0.0;
  int episode_updates_ = 0;

  // last, so that its thread stops before anything it uses goes
  std::unique_ptr<nn::HelperThread> helper_;
};

}  // namespace navlab::rl

#endif  // NAVLAB_RL_DQN_H_
