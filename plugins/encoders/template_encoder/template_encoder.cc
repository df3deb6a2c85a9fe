// template_encoder: the implementation. Read template_encoder.h first.
#include "template_encoder.h"

#include <memory>  // std::make_unique
#include <string>  // std::to_string

#include "navlab/error.h"  // PluginError

namespace navlab::template_encoder {

TemplateEncoder::TemplateEncoder(const ParamSet& params,
                                 const EncoderContext& context)
    : scale_(static_cast<float>(params.GetFloat("scale"))),
      spec_(context.input) {  // start from a copy of the input layout
  // EDIT: describe your output. Here every element keeps its name and kind;
  // continuous ranges are scaled like the values (scale > 0, so low stays
  // below high). Ranges are doubles: scale them with the exact parameter.
  const double scale = params.GetFloat("scale");
  for (ObservationElement& e : spec_.elements) {
    if (e.kind == ObservationElement::Kind::kContinuous) {
      e.low *= scale;
      e.high *= scale;
    }
  }
}

void TemplateEncoder::Encode(std::span<const float> input, int previous_action,
                             std::span<float> output) {
  (void)previous_action;  // not used by this encoder
  // The runner sizes the buffers from the specs; a mismatch is a bug.
  // (Building the message allocates, but only on this error path.)
  if (input.size() != spec_.elements.size() ||
      output.size() != spec_.elements.size()) {
    throw PluginError("template_encoder: expected " +
                      std::to_string(spec_.elements.size()) + " values");
  }
  // EDIT: your encoding. `size_t` is the unsigned type of sizes and indices.
  for (size_t i = 0; i < input.size(); ++i) {
    const bool continuous =
        spec_.elements[i].kind == ObservationElement::Kind::kContinuous;
    output[i] = continuous ? input[i] * scale_ : input[i];
  }
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "template_encoder";  // EDIT: the name used in experiment files
  d.kind = PluginKind::kEncoder;
  d.summary =
      "Template: multiplies continuous elements by `scale`; copy it to write "
      "an encoder.";
  // Every parameter: name and default (the type follows from the helper),
  // unit ("" when it has none), allowed range, and one sentence of doc.
  // EDIT: your parameters; keep README.md's table in step.
  d.params = {
      FloatParam("scale", 1.0)
          .Unit("")
          .Range(0.001, 1000.0)
          .Doc("Factor applied to every continuous element and its range."),
  };
  // The factory: how the host makes an instance for one chain position.
  d.make_encoder = [](const ParamSet& params, const EncoderContext& context) {
    return std::make_unique<TemplateEncoder>(params, context);
  };
  return d;
}

}  // namespace navlab::template_encoder

// The library's one exported entry point. EDIT: the namespace.
NAVLAB_REGISTER_PLUGIN(navlab::template_encoder::Describe)
