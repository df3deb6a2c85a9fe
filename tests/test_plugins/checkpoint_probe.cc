// checkpoint_probe: a test-only agent whose saved state the tests can read.
// It acts uniformly at random; Save writes state.txt holding the number of
// episodes it has completed, Load reads it back, and its metrics report what
// was loaded and the mode, so a test sees which folder was saved when and
// which one an eval loaded. Its action values are made up from the
// observation; `action_values` also makes it return none, or a count that
// changes after the first step (which eval must refuse). It declares both
// kinds of internals (navlab/internals.h) and, with a recorder, reports made
// up ones whose values the eval tests check exactly: at step t of an
// episode, for layers 0 and 1 of one head, uniform weights over a context
// of min(t + 1, 3) keys, and a hidden state {t, o_0}; `internals`
// = "silent" reports nothing (which eval must refuse).
#include <algorithm>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "navlab/io.h"
#include "navlab/plugin.h"
#include "navlab/random.h"

namespace {

using navlab::Agent;

class CheckpointProbe : public Agent {
 public:
  CheckpointProbe(const navlab::ParamSet& params,
                  const navlab::AgentContext& context)
      : num_actions_(context.env->num_actions),
        values_mode_(params.GetString("action_values")),
        silent_(params.GetString("internals") == "silent"),
        rng_(context.exploration_seed) {}

  void BeginEpisode(int episode) override {
    (void)episode;
    step_ = 0;
  }

  int Act(std::span<const float> observation,
          const navlab::StepInfo& info) override {
    (void)info;
    values_.clear();
    if (values_mode_ == "all" || (values_mode_ == "change" && step_ == 0)) {
      const float base = observation.empty() ? 0.0f : observation[0];
      for (int a = 0; a < num_actions_; ++a) {
        values_.push_back(base + static_cast<float>(a) / 3.0f);
      }
    } else if (values_mode_ == "change") {
      values_.push_back(1.0f);
    }
    if (recorder_ != nullptr && !silent_) {
      const size_t keys = static_cast<size_t>(std::min(step_ + 1, 3));
      const std::vector<float> weights(keys, 1.0f / static_cast<float>(keys));
      for (int layer = 1; layer >= 0; --layer) {  // any order will do
        recorder_->OnAttention(layer, 0, weights);
      }
      const float state[] = {static_cast<float>(step_),
                             observation.empty() ? 0.0f : observation[0]};
      recorder_->OnHidden(state);
    }
    ++step_;
    return static_cast<int>(
        rng_.UniformInt(static_cast<uint64_t>(num_actions_)));
  }

  void Observe(const navlab::Transition& transition) override {
    (void)transition;
  }
  void EndEpisode() override { ++episodes_; }
  void SetMode(Mode mode) override { eval_ = mode == Mode::kEval; }
  std::span<const float> ActionValues() const override { return values_; }
  void SetRecorder(navlab::InternalsRecorder* recorder) override {
    recorder_ = recorder;
  }

  std::vector<std::string> MetricNames() const override {
    return {"episodes_done", "loaded", "eval_mode"};
  }
  void Metrics(std::span<double> out) const override {
    out[0] = static_cast<double>(episodes_);
    out[1] = static_cast<double>(loaded_);
    out[2] = eval_ ? 1.0 : 0.0;
  }

  void Save(const std::filesystem::path& dir) const override {
    navlab::WriteFileAtomic(dir / "state.txt", std::to_string(episodes_));
  }
  void Load(const std::filesystem::path& dir) override {
    std::ifstream in(dir / "state.txt");
    if (!(in >> loaded_)) {
      throw navlab::Error("checkpoint_probe: no state.txt in " + dir.string());
    }
  }

 private:
  int num_actions_;
  std::string values_mode_;
  bool silent_;
  navlab::InternalsRecorder* recorder_ = nullptr;
  navlab::Rng rng_;
  std::vector<float> values_;
  int step_ = 0;
  int64_t episodes_ = 0;
  int64_t loaded_ = -1;  // -1: nothing loaded
  bool eval_ = false;
};

navlab::PluginDescriptor Describe() {
  navlab::PluginDescriptor d;
  d.name = "checkpoint_probe";
  d.kind = navlab::PluginKind::kAgent;
  d.summary = "Test agent: random actions, a visible saved state.";
  d.params = {navlab::StringParam("action_values", "all")
                  .Choices({"all", "none", "change"})
                  .Doc("Action values per step: one per action, none, or one "
                       "per action at the first step and one after it."),
              navlab::StringParam("internals", "report")
                  .Choices({"report", "silent"})
                  .Doc("With a recorder: report made-up attention and "
                       "hidden state, or nothing.")};
  d.records = {.attention = true, .hidden = true};
  d.make_agent = [](const navlab::ParamSet& params,
                    const navlab::AgentContext& context) {
    return std::make_unique<CheckpointProbe>(params, context);
  };
  return d;
}

}  // namespace

NAVLAB_REGISTER_PLUGIN(Describe)
