// Tests of template_encoder: what its README promises. Copy and adapt them
// with the plugin.
#include "template_encoder.h"

#include <gtest/gtest.h>

#include <map>
#include <string>
#include <vector>

#include "navlab/error.h"
#include "navlab/params.h"

namespace navlab::template_encoder {
namespace {

using Kind = ObservationElement::Kind;

// The parameters as the host would resolve them: defaults, then `user`.
ParamSet Resolve(const std::map<std::string, UserValue>& user = {}) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

ParamSet Scale(double scale) {
  return Resolve({{"scale", UserValue{scale, {}}}});
}

// Two sight lines, [d0, c0, d1, c1], distances in [0, 20], colours 0 or 1.
EncoderContext Sightlines() {
  EncoderContext context;
  context.input.elements = {{"d0", Kind::kContinuous, 0.0, 20.0, 0},
                            {"c0", Kind::kCategorical, 0.0, 0.0, 2},
                            {"d1", Kind::kContinuous, 0.0, 20.0, 0},
                            {"c1", Kind::kCategorical, 0.0, 0.0, 2}};
  return context;
}

TEST(TemplateEncoderTest, Descriptor) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "template_encoder");
  EXPECT_EQ(d.kind, PluginKind::kEncoder);
  ASSERT_EQ(d.params.size(), 1u);
  EXPECT_EQ(d.params[0].name, "scale");
  EXPECT_EQ(std::get<double>(d.params[0].default_value), 1.0);
}

TEST(TemplateEncoderTest, ScalesContinuousElementsOnly) {
  TemplateEncoder encoder(Scale(0.05), Sightlines());
  const std::vector<float> input = {10.0f, 1.0f, 4.0f, 0.0f};
  std::vector<float> output(4);
  encoder.Encode(input, -1, output);
  EXPECT_FLOAT_EQ(output[0], 0.5f);
  EXPECT_EQ(output[1], 1.0f);  // a colour id is not a quantity: unchanged
  EXPECT_FLOAT_EQ(output[2], 0.2f);
  EXPECT_EQ(output[3], 0.0f);
}

TEST(TemplateEncoderTest, OutputSpecScalesTheRanges) {
  TemplateEncoder encoder(Scale(0.05), Sightlines());
  const ObservationSpec& out = encoder.output_spec();
  ASSERT_EQ(out.size(), 4);
  EXPECT_EQ(out.elements[0].name, "d0");
  EXPECT_DOUBLE_EQ(out.elements[0].high, 1.0);
  EXPECT_EQ(out.elements[1].kind, Kind::kCategorical);
  EXPECT_EQ(out.elements[1].num_categories, 2);
}

TEST(TemplateEncoderTest, DefaultIsTheIdentity) {
  TemplateEncoder encoder(Resolve(), Sightlines());
  const std::vector<float> input = {13.25f, 1.0f, 0.5f, 1.0f};
  std::vector<float> output(4);
  encoder.Encode(input, 2, output);
  EXPECT_EQ(output, input);
}

TEST(TemplateEncoderTest, ChainsWithItself) {
  // The second stage's input is the first stage's output.
  TemplateEncoder first(Scale(2.0), Sightlines());
  EncoderContext next;
  next.input = first.output_spec();
  TemplateEncoder second(Scale(3.0), next);
  EXPECT_DOUBLE_EQ(second.output_spec().elements[2].high, 120.0);
  const std::vector<float> input = {1.0f, 1.0f, 2.0f, 0.0f};
  std::vector<float> mid(4), out(4);
  first.Encode(input, -1, mid);
  second.Encode(mid, -1, out);
  EXPECT_EQ(out, (std::vector<float>{6.0f, 1.0f, 12.0f, 0.0f}));
}

TEST(TemplateEncoderTest, RejectsWrongSizes) {
  TemplateEncoder encoder(Resolve(), Sightlines());
  const std::vector<float> input(3);
  std::vector<float> output(4);
  EXPECT_THROW(encoder.Encode(input, -1, output), PluginError);
}

TEST(TemplateEncoderTest, RejectsBadParameters) {
  EXPECT_THROW(Scale(0.0), ConfigError);     // below the range
  EXPECT_THROW(Scale(5000.0), ConfigError);  // above it
  EXPECT_THROW(Resolve({{"scale", UserValue{std::string("x2"), {}}}}),
               ConfigError);
  EXPECT_THROW(Resolve({{"scael", UserValue{2.0, {}}}}), ConfigError);
}

}  // namespace
}  // namespace navlab::template_encoder
