#include "previous_action.h"

#include <algorithm>
#include <memory>
#include <string>

#include "navlab/error.h"

namespace navlab::previous_action {

namespace {

constexpr const char* kName = "previous_action";

std::string Message(const std::string& text) {
  return std::string(kName) + ": " + text;
}

}  // namespace

PreviousActionEncoder::PreviousActionEncoder(const ParamSet& params,
                                             const EncoderContext& context)
    : input_size_(context.input.size()), spec_(context.input) {
  (void)params;
  if (context.env == nullptr || context.env->num_actions < 1) {
    throw PluginError(Message("needs an environment with at least one action"));
  }
  num_actions_ = context.env->num_actions;
  const auto& names = context.env->action_names;
  const bool named = names.size() == static_cast<size_t>(num_actions_);
  for (int a = 0; a < num_actions_; ++a) {
    std::string name = "prev_action=";
    name += named ? names[a] : std::to_string(a);
    spec_.elements.push_back(
        {name, ObservationElement::Kind::kContinuous, 0.0, 1.0, 0});
  }
}

void PreviousActionEncoder::Encode(std::span<const float> input,
                                   int previous_action,
                                   std::span<float> output) {
  if (input.size() != static_cast<size_t>(input_size_) ||
      output.size() != static_cast<size_t>(spec_.size())) {
    throw PluginError(Message(
        "Encode got " + std::to_string(input.size()) + " inputs and " +
        std::to_string(output.size()) + " outputs, expected " +
        std::to_string(input_size_) + " and " + std::to_string(spec_.size())));
  }
  if (previous_action < -1 || previous_action >= num_actions_) {
    throw PluginError(
        Message("previous action " + std::to_string(previous_action) +
                " is outside [-1, " + std::to_string(num_actions_) + ")"));
  }
  std::copy(input.begin(), input.end(), output.begin());
  const auto one_hot = output.subspan(input.size());
  std::fill(one_hot.begin(), one_hot.end(), 0.0f);
  if (previous_action >= 0) one_hot[previous_action] = 1.0f;
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = kName;
  d.kind = PluginKind::kEncoder;
  d.summary =
      "Appends the one-hot of the previous action (all zeros at an episode's "
      "first observation).";
  d.make_encoder = [](const ParamSet& params, const EncoderContext& context) {
    return std::make_unique<PreviousActionEncoder>(params, context);
  };
  return d;
}

}  // namespace navlab::previous_action

NAVLAB_REGISTER_PLUGIN(navlab::previous_action::Describe)
