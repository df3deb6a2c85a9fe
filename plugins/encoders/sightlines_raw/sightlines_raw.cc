#include "sightlines_raw.h"

#include <algorithm>
#include <memory>
#include <string>

#include "navlab/error.h"

namespace navlab::sightlines_raw {

namespace {
constexpr const char* kName = "sightlines_raw";
}  // namespace

SightlinesRawEncoder::SightlinesRawEncoder(const ParamSet& params,
                                           const EncoderContext& context)
    : spec_(context.input) {
  (void)params;
}

void SightlinesRawEncoder::Encode(std::span<const float> input,
                                  int previous_action,
                                  std::span<float> output) {
  (void)previous_action;
  const size_t n = spec_.elements.size();
  if (input.size() != n || output.size() != n) {
    throw PluginError(std::string(kName) + ": Encode got " +
                      std::to_string(input.size()) + " inputs and " +
                      std::to_string(output.size()) + " outputs, expected " +
                      std::to_string(n));
  }
  std::copy(input.begin(), input.end(), output.begin());
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = kName;
  d.kind = PluginKind::kEncoder;
  d.summary =
      "Identity: the agent sees the environment's observation unchanged.";
  d.make_encoder = [](const ParamSet& params, const EncoderContext& context) {
    return std::make_unique<SightlinesRawEncoder>(params, context);
  };
  return d;
}

}  // namespace navlab::sightlines_raw

NAVLAB_REGISTER_PLUGIN(navlab::sightlines_raw::Describe)
