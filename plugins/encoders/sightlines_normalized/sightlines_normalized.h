// Normalises an observation for a neural network: every continuous element
// is mapped to [0, 1] through its declared range, every categorical element
// becomes a one-hot block. For sight lines ([d0, c0, d1, c1, ...], distances
// in [0, diameter]) that is distance / largest possible distance, and one
// element per colour.
#ifndef NAVLAB_PLUGINS_ENCODERS_SIGHTLINES_NORMALIZED_H_
#define NAVLAB_PLUGINS_ENCODERS_SIGHTLINES_NORMALIZED_H_

#include <span>
#include <vector>

#include "navlab/encoder.h"
#include "navlab/params.h"
#include "navlab/plugin.h"

namespace navlab::sightlines_normalized {

// Input element i, continuous in [low, high]:  one output, (x - low) /
// (high - low), named like the input.
// Input element i, categorical with n ids: n outputs, 1 at the id and 0
// elsewhere, named "<name>=0" ... "<name>=<n-1>".
// Every output element is continuous in [0, 1]. Works on any input spec, so
// it can follow another encoder in a chain.
class SightlinesNormalizedEncoder : public ObservationEncoder {
 public:
  // Throws PluginError if a continuous input has an empty or infinite range
  // or a categorical input has no categories.
  SightlinesNormalizedEncoder(const ParamSet& params,
                              const EncoderContext& context);

  const ObservationSpec& output_spec() const override { return spec_; }
  // Nothing carries over between episodes: nothing to save for a resume.
  void SaveState(StateWriter&) const override {}
  void LoadState(const StateReader&) override {}
  // Throws PluginError on a categorical value that is not a valid id.
  void Encode(std::span<const float> input, int previous_action,
              std::span<float> output) override;

 private:
  // How the input elements are written, precomputed so that Encode runs two
  // branch-free loops: one over the continuous elements, one over the
  // categorical ones (after zeroing the whole output once).
  struct Continuous {
    int in = 0;              // input index
    int out = 0;             // output index
    double low = 0.0;
    double inv_range = 1.0;  // 1 / (high - low)
  };
  struct Categorical {
    int in = 0;              // input index
    int out = 0;             // first output index
    int num_categories = 0;
  };

  bool clip_;
  std::vector<Continuous> continuous_;
  std::vector<Categorical> categorical_;
  int input_size_ = 0;
  ObservationSpec spec_;
};

// The plugin's descriptor (name "sightlines_normalized").
PluginDescriptor Describe();

}  // namespace navlab::sightlines_normalized

#endif  // NAVLAB_PLUGINS_ENCODERS_SIGHTLINES_NORMALIZED_H_
