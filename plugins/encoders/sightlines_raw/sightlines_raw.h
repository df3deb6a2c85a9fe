// The identity encoder: the agent sees the environment's observation as it
// is, e.g. the paper's interleaved sight lines [d0, c0, d1, c1, ...] with
// unnormalised distances and colour ids.
#ifndef NAVLAB_PLUGINS_ENCODERS_SIGHTLINES_RAW_H_
#define NAVLAB_PLUGINS_ENCODERS_SIGHTLINES_RAW_H_

#include <span>

#include "navlab/encoder.h"
#include "navlab/params.h"
#include "navlab/plugin.h"

namespace navlab::sightlines_raw {

// Copies its input to its output; the output spec is the input spec.
class SightlinesRawEncoder : public ObservationEncoder {
 public:
  SightlinesRawEncoder(const ParamSet& params, const EncoderContext& context);

  const ObservationSpec& output_spec() const override { return spec_; }
  // Nothing carries over between episodes: nothing to save for a resume.
  void SaveState(StateWriter&) const override {}
  void LoadState(const StateReader&) override {}
  void Encode(std::span<const float> input, int previous_action,
              std::span<float> output) override;

 private:
  ObservationSpec spec_;
};

// The plugin's descriptor (name "sightlines_raw", no parameters).
PluginDescriptor Describe();

}  // namespace navlab::sightlines_raw

#endif  // NAVLAB_PLUGINS_ENCODERS_SIGHTLINES_RAW_H_
