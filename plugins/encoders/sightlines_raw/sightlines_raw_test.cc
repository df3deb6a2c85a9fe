#include "sightlines_raw.h"

#include <gtest/gtest.h>

#include <map>
#include <string>
#include <vector>

#include "navlab/error.h"
#include "navlab/params.h"

namespace navlab::sightlines_raw {
namespace {

// The paper's layout for `n` sight lines: [d0, c0, d1, c1, ...], distances in
// [0, 20] (the pool's diameter), colour ids in {0, 1}.
ObservationSpec SightlineSpec(int n) {
  ObservationSpec spec;
  for (int i = 0; i < n; ++i) {
    // Appending (not "d" + ...) sidesteps a false -Wrestrict in g++ 12.
    std::string d = "d", c = "c";
    d += std::to_string(i);
    c += std::to_string(i);
    spec.elements.push_back(
        {d, ObservationElement::Kind::kContinuous, 0.0, 20.0, 0});
    spec.elements.push_back(
        {c, ObservationElement::Kind::kCategorical, 0.0, 0.0, 2});
  }
  return spec;
}

ParamSet Resolve(const std::map<std::string, UserValue>& user = {}) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

TEST(SightlinesRawTest, DescriptorIsAnEncoderWithoutParameters) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "sightlines_raw");
  EXPECT_EQ(d.kind, PluginKind::kEncoder);
  EXPECT_TRUE(d.params.empty());
  EXPECT_TRUE(d.make_encoder);
  EXPECT_FALSE(d.make_agent);
  EXPECT_FALSE(d.make_env);
}

TEST(SightlinesRawTest, OutputSpecIsInputSpec) {
  EncoderContext context;
  context.input = SightlineSpec(12);
  const auto encoder = Describe().make_encoder(Resolve(), context);
  const ObservationSpec& out = encoder->output_spec();
  ASSERT_EQ(out.size(), 24);
  for (int i = 0; i < out.size(); ++i) {
    const ObservationElement& a = out.elements[i];
    const ObservationElement& b = context.input.elements[i];
    EXPECT_EQ(a.name, b.name);
    EXPECT_EQ(a.kind, b.kind);
    EXPECT_EQ(a.low, b.low);
    EXPECT_EQ(a.high, b.high);
    EXPECT_EQ(a.num_categories, b.num_categories);
  }
  EXPECT_EQ(out.elements[0].name, "d0");
  EXPECT_EQ(out.elements[23].name, "c11");
}

TEST(SightlinesRawTest, CopiesTheInput) {
  EncoderContext context;
  context.input = SightlineSpec(3);
  SightlinesRawEncoder encoder(Resolve(), context);
  const std::vector<float> input = {19.5f, 1.0f, 0.25f, 0.0f, 7.0f, 1.0f};
  std::vector<float> output(6, -1.0f);
  encoder.Encode(input, -1, output);
  EXPECT_EQ(output, input);
  // The previous action plays no part.
  std::vector<float> again(6, -1.0f);
  encoder.Encode(input, 2, again);
  EXPECT_EQ(again, input);
}

TEST(SightlinesRawTest, RejectsWrongSizes) {
  EncoderContext context;
  context.input = SightlineSpec(2);
  SightlinesRawEncoder encoder(Resolve(), context);
  std::vector<float> input(3), output(4);
  EXPECT_THROW(encoder.Encode(input, -1, output), PluginError);
}

TEST(SightlinesRawTest, RejectsUnknownParameter) {
  EXPECT_THROW(Resolve({{"scale", {2.0, {}}}}), ConfigError);
}

}  // namespace
}  // namespace navlab::sightlines_raw
