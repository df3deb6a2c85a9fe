// template_encoder: a minimal navlab observation encoder, written to be
// copied. It multiplies every continuous element by the parameter `scale`
// and passes categorical elements through unchanged.
//
// An encoder sits between the environment and the agent and rewrites each
// observation vector. Encoders can be chained in an experiment file; each one
// is told the layout of its input (the environment's observation, or the
// output of the encoder before it) and must declare the layout of its output.
//
// To make your own encoder, copy this folder (see README.md), rename
// `template_encoder` / `TemplateEncoder`, then change the parts marked
// "EDIT".
#ifndef NAVLAB_PLUGINS_ENCODERS_TEMPLATE_ENCODER_H_
#define NAVLAB_PLUGINS_ENCODERS_TEMPLATE_ENCODER_H_

#include <span>  // std::span: a view of a run of floats, without copying

#include "navlab/encoder.h"  // ObservationEncoder, the interface
#include "navlab/params.h"   // ParamSet: the resolved parameters
#include "navlab/plugin.h"   // PluginDescriptor, EncoderContext

// EDIT: rename with the folder.
namespace navlab::template_encoder {

// `: public ObservationEncoder` means this class is an ObservationEncoder:
// it provides the functions that interface declares (marked `override`).
class TemplateEncoder : public ObservationEncoder {
 public:
  // Builds the output layout from the input layout (context.input).
  TemplateEncoder(const ParamSet& params, const EncoderContext& context);

  // The layout of Encode's output. Here: the input's elements, with the
  // range [low, high] of each continuous one multiplied by `scale`.
  const ObservationSpec& output_spec() const override { return spec_; }

  // Called at each episode start. This encoder keeps no state between
  // observations, so there is nothing to do; an encoder that stacks the last
  // few frames, say, would clear them here.
  void Reset() override {}

  // Resuming an interrupted run (navlab/state.h): save and restore whatever
  // Reset does not clear. This encoder keeps nothing, so both are empty; an
  // encoder with a noise stream would save it with out.PutRng("noise", rng_)
  // and restore it with in.GetRng("noise", rng_).
  void SaveState(StateWriter&) const override {}
  void LoadState(const StateReader&) override {}

  // Writes the encoding of `input` into `output`. Called on every step:
  // it must not allocate memory (no new vectors or strings).
  void Encode(std::span<const float> input, int previous_action,
              std::span<float> output) override;

 private:
  float scale_;           // the `scale` parameter, as the values' type
  ObservationSpec spec_;  // the output layout
};

// The plugin's description: name, kind, parameters and factory. The host
// reads it through the entry point; tests call it directly.
PluginDescriptor Describe();

}  // namespace navlab::template_encoder

#endif  // NAVLAB_PLUGINS_ENCODERS_TEMPLATE_ENCODER_H_
