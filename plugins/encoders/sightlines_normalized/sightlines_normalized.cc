#include "sightlines_normalized.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>

#include "navlab/error.h"

namespace navlab::sightlines_normalized {

namespace {

constexpr const char* kName = "sightlines_normalized";

std::string Message(const std::string& text) {
  return std::string(kName) + ": " + text;
}

}  // namespace

SightlinesNormalizedEncoder::SightlinesNormalizedEncoder(
    const ParamSet& params, const EncoderContext& context)
    : clip_(params.GetBool("clip")), input_size_(context.input.size()) {
  using Kind = ObservationElement::Kind;
  for (size_t i = 0; i < context.input.elements.size(); ++i) {
    const ObservationElement& e = context.input.elements[i];
    const int in = static_cast<int>(i);
    const int out = spec_.size();
    if (e.kind == Kind::kCategorical) {
      if (e.num_categories < 1) {
        throw PluginError(Message("input element `" + e.name + "` has " +
                                  std::to_string(e.num_categories) +
                                  " categories; it needs at least 1"));
      }
      categorical_.push_back({in, out, e.num_categories});
      for (int k = 0; k < e.num_categories; ++k) {
        std::string name = e.name;
        name += '=';
        name += std::to_string(k);
        spec_.elements.push_back({name, Kind::kContinuous, 0.0, 1.0, 0});
      }
    } else {
      if (!std::isfinite(e.low) || !std::isfinite(e.high) || e.high <= e.low) {
        throw PluginError(Message(
            "input element `" + e.name + "` has range [" +
            std::to_string(e.low) + ", " + std::to_string(e.high) +
            "], which cannot be mapped to [0, 1]; it needs low < high, both "
            "finite"));
      }
      continuous_.push_back({in, out, e.low, 1.0 / (e.high - e.low)});
      spec_.elements.push_back({e.name, Kind::kContinuous, 0.0, 1.0, 0});
    }
  }
}

void SightlinesNormalizedEncoder::Encode(std::span<const float> input,
                                         int previous_action,
                                         std::span<float> output) {
  (void)previous_action;
  if (input.size() != static_cast<size_t>(input_size_) ||
      output.size() != static_cast<size_t>(spec_.size())) {
    throw PluginError(Message(
        "Encode got " + std::to_string(input.size()) + " inputs and " +
        std::to_string(output.size()) + " outputs, expected " +
        std::to_string(input_size_) + " and " + std::to_string(spec_.size())));
  }
  float* out = output.data();
  std::fill(output.begin(), output.end(), 0.0f);
  for (const Continuous& c : continuous_) {
    double v = (static_cast<double>(input[static_cast<size_t>(c.in)]) - c.low) * c.inv_range;
    if (clip_) v = std::clamp(v, 0.0, 1.0);
    out[c.out] = static_cast<float>(v);
  }
  for (const Categorical& c : categorical_) {
    // Ids arrive as floats; accept only exact integers in range, since
    // anything else is a bug in the stage before.
    const float x = input[static_cast<size_t>(c.in)];
    const bool in_range = x >= 0.0f && x < static_cast<float>(c.num_categories);
    const int id = in_range ? static_cast<int>(x) : -1;
    if (!in_range || x != static_cast<float>(id)) [[unlikely]] {
      throw PluginError(Message("element " + std::to_string(c.in) +
                                " should be a category id in [0, " +
                                std::to_string(c.num_categories) + "), got " +
                                std::to_string(x)));
    }
    out[c.out + id] = 1.0f;
  }
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = kName;
  d.kind = PluginKind::kEncoder;
  d.summary =
      "Continuous elements scaled to [0, 1] by their range, categorical "
      "elements one-hot.";
  d.params = {
      BoolParam("clip", true)
          .Unit("")
          .Doc("Clamp normalised continuous values to [0, 1] when the input "
               "strays outside its declared range."),
  };
  d.make_encoder = [](const ParamSet& params, const EncoderContext& context) {
    return std::make_unique<SightlinesNormalizedEncoder>(params, context);
  };
  return d;
}

}  // namespace navlab::sightlines_normalized

NAVLAB_REGISTER_PLUGIN(navlab::sightlines_normalized::Describe)
