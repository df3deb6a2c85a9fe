// Appends the one-hot of the previous action to the observation, so that an
// agent without memory knows what it just did (a turn changes the sight
// lines differently from a step).
#ifndef NAVLAB_PLUGINS_ENCODERS_PREVIOUS_ACTION_H_
#define NAVLAB_PLUGINS_ENCODERS_PREVIOUS_ACTION_H_

#include <span>

#include "navlab/encoder.h"
#include "navlab/params.h"
#include "navlab/plugin.h"

namespace navlab::previous_action {

// Output = the input unchanged, then num_actions elements (the
// environment's action count): 1 at the previous action, 0 elsewhere, and all
// 0 at the first observation of an episode (previous_action == -1). The
// appended elements are continuous in [0, 1], named "prev_action=<action
// name>" (or "prev_action=<index>" when the environment names no actions).
class PreviousActionEncoder : public ObservationEncoder {
 public:
  // Throws PluginError without an environment or with no actions.
  PreviousActionEncoder(const ParamSet& params, const EncoderContext& context);

  const ObservationSpec& output_spec() const override { return spec_; }
  // Nothing carries over between episodes: nothing to save for a resume.
  void SaveState(StateWriter&) const override {}
  void LoadState(const StateReader&) override {}
  // Throws PluginError on an action outside [-1, num_actions).
  void Encode(std::span<const float> input, int previous_action,
              std::span<float> output) override;

 private:
  int input_size_ = 0;
  int num_actions_ = 0;
  ObservationSpec spec_;
};

// The plugin's descriptor (name "previous_action", no parameters).
PluginDescriptor Describe();

}  // namespace navlab::previous_action

#endif  // NAVLAB_PLUGINS_ENCODERS_PREVIOUS_ACTION_H_
