#include "sightlines_normalized.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <map>
#include <new>
#include <string>
#include <vector>

#include "navlab/error.h"
#include "testing/allocation_counter.h"
#include "navlab/params.h"


namespace navlab::sightlines_normalized {
namespace {

using Kind = ObservationElement::Kind;

ObservationElement Continuous(const std::string& name, double low,
                              double high) {
  return {name, Kind::kContinuous, low, high, 0};
}
ObservationElement Categorical(const std::string& name, int n) {
  return {name, Kind::kCategorical, 0.0, 0.0, n};
}

// The paper's layout for `n` sight lines: [d0, c0, d1, c1, ...], distances in
// [0, 20] (the pool's diameter), colour ids in {0, 1}.
ObservationSpec SightlineSpec(int n) {
  ObservationSpec spec;
  for (int i = 0; i < n; ++i) {
    // Appending (not "d" + ...) sidesteps a false -Wrestrict in g++ 12.
    std::string d = "d", c = "c";
    d += std::to_string(i);
    c += std::to_string(i);
    spec.elements.push_back(Continuous(d, 0.0, 20.0));
    spec.elements.push_back(Categorical(c, 2));
  }
  return spec;
}

ParamSet Resolve(const std::map<std::string, UserValue>& user = {}) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

std::vector<float> Encode(ObservationEncoder& encoder,
                          const std::vector<float>& input) {
  std::vector<float> out(static_cast<size_t>(encoder.output_spec().size()),
                         -7.0f);
  encoder.Encode(input, -1, out);
  return out;
}

TEST(SightlinesNormalizedTest, Descriptor) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "sightlines_normalized");
  EXPECT_EQ(d.kind, PluginKind::kEncoder);
  ASSERT_EQ(d.params.size(), 1u);
  EXPECT_EQ(d.params[0].name, "clip");
  EXPECT_EQ(d.params[0].type, ParamType::kBool);
  EXPECT_FALSE(d.params[0].doc.empty());
  EXPECT_TRUE(d.make_encoder);
}

TEST(SightlinesNormalizedTest, OutputSpecOfThePaperLayout) {
  EncoderContext context;
  context.input = SightlineSpec(12);
  SightlinesNormalizedEncoder encoder(Resolve(), context);
  const ObservationSpec& out = encoder.output_spec();
  // 12 distances + 12 colours x 2 categories.
  ASSERT_EQ(out.size(), 36);
  const std::vector<std::string> first = {"d0", "c0=0", "c0=1",
                                          "d1", "c1=0", "c1=1"};
  for (size_t i = 0; i < first.size(); ++i) {
    EXPECT_EQ(out.elements[i].name, first[i]);
  }
  EXPECT_EQ(out.elements[33].name, "d11");
  EXPECT_EQ(out.elements[35].name, "c11=1");
  for (const auto& e : out.elements) {
    EXPECT_EQ(e.kind, Kind::kContinuous) << e.name;
    EXPECT_EQ(e.low, 0.0) << e.name;
    EXPECT_EQ(e.high, 1.0) << e.name;
  }
}

TEST(SightlinesNormalizedTest, HandComputedSightlines) {
  EncoderContext context;
  context.input = SightlineSpec(3);
  SightlinesNormalizedEncoder encoder(Resolve(), context);
  // d0 = 5 of 20, colour 1; d1 = 20 (the far wall), colour 0; d2 = 0.
  const std::vector<float> out =
      Encode(encoder, {5.0f, 1.0f, 20.0f, 0.0f, 0.0f, 1.0f});
  const std::vector<float> expected = {0.25f, 0.0f, 1.0f, 1.0f, 1.0f,
                                       0.0f,  0.0f, 0.0f, 1.0f};
  EXPECT_EQ(out, expected);
}

TEST(SightlinesNormalizedTest, OffsetRangesAndWiderCategories) {
  EncoderContext context;
  context.input.elements = {Continuous("h", -2.0, 6.0), Categorical("k", 3),
                            Continuous("t", 10.0, 12.0)};
  SightlinesNormalizedEncoder encoder(Resolve(), context);
  ASSERT_EQ(encoder.output_spec().size(), 5);
  EXPECT_EQ(encoder.output_spec().elements[3].name, "k=2");
  const std::vector<float> out = Encode(encoder, {0.0f, 2.0f, 11.5f});
  ASSERT_EQ(out.size(), 5u);
  EXPECT_FLOAT_EQ(out[0], 0.25f);  // (0 - -2) / 8
  EXPECT_EQ(out[1], 0.0f);
  EXPECT_EQ(out[2], 0.0f);
  EXPECT_EQ(out[3], 1.0f);
  EXPECT_FLOAT_EQ(out[4], 0.75f);  // (11.5 - 10) / 2
  // The one-hot block is rewritten, not accumulated.
  const std::vector<float> again = Encode(encoder, {6.0f, 0.0f, 10.0f});
  EXPECT_EQ(again, (std::vector<float>{1.0f, 1.0f, 0.0f, 0.0f, 0.0f}));
}

TEST(SightlinesNormalizedTest, ClipsOutOfRangeValuesUnlessTold) {
  EncoderContext context;
  context.input.elements = {Continuous("d0", 0.0, 20.0),
                            Continuous("d1", 0.0, 20.0)};
  SightlinesNormalizedEncoder clipped(Resolve(), context);
  EXPECT_EQ(Encode(clipped, {25.0f, -1.0f}), (std::vector<float>{1.0f, 0.0f}));
  SightlinesNormalizedEncoder raw(Resolve({{"clip", {false, {}}}}), context);
  const std::vector<float> out = Encode(raw, {25.0f, -1.0f});
  EXPECT_FLOAT_EQ(out[0], 1.25f);
  EXPECT_FLOAT_EQ(out[1], -0.05f);
}

TEST(SightlinesNormalizedTest, RejectsInvalidCategoryIds) {
  EncoderContext context;
  context.input = SightlineSpec(1);
  SightlinesNormalizedEncoder encoder(Resolve(), context);
  std::vector<float> out(3);
  for (float bad :
       {2.0f, -1.0f, 0.5f, std::numeric_limits<float>::quiet_NaN(), 1e30f}) {
    const std::vector<float> input = {1.0f, bad};
    EXPECT_THROW(encoder.Encode(input, -1, out), PluginError) << bad;
  }
  const std::vector<float> wrong_size = {1.0f};
  EXPECT_THROW(encoder.Encode(wrong_size, -1, out), PluginError);
}

TEST(SightlinesNormalizedTest, RejectsInputsItCannotNormalise) {
  const double inf = std::numeric_limits<double>::infinity();
  for (const ObservationElement& e :
       {Continuous("x", 0.0, inf), Continuous("x", 3.0, 3.0),
        Continuous("x", 2.0, 1.0), Categorical("c", 0)}) {
    EncoderContext context;
    context.input.elements = {e};
    EXPECT_THROW(SightlinesNormalizedEncoder(Resolve(), context), PluginError)
        << e.low << " " << e.high << " " << e.num_categories;
  }
}

TEST(SightlinesNormalizedTest, ChainOfTwoIsIdempotent) {
  // A second stage sees [0, 1] continuous elements only and changes nothing:
  // the encoder works on its predecessor's output spec.
  EncoderContext first_context;
  first_context.input = SightlineSpec(2);
  SightlinesNormalizedEncoder first(Resolve(), first_context);
  EncoderContext second_context;
  second_context.input = first.output_spec();
  SightlinesNormalizedEncoder second(Resolve(), second_context);
  ASSERT_EQ(second.output_spec().size(), 6);
  EXPECT_EQ(second.output_spec().elements[2].name, "c0=1");
  const std::vector<float> once = Encode(first, {10.0f, 0.0f, 2.0f, 1.0f});
  EXPECT_EQ(once, (std::vector<float>{0.5f, 1.0f, 0.0f, 0.1f, 0.0f, 1.0f}));
  EXPECT_EQ(Encode(second, once), once);
}

TEST(SightlinesNormalizedTest, EncodeDoesNotAllocate) {
  EncoderContext context;
  context.input = SightlineSpec(12);
  SightlinesNormalizedEncoder encoder(Resolve(), context);
  std::vector<float> input(24, 1.0f), output(36);
  const long before = navlab::test_support::AllocationCount();
  for (int i = 0; i < 100; ++i) encoder.Encode(input, i % 4, output);
  EXPECT_EQ(navlab::test_support::AllocationCount(), before);
}

TEST(SightlinesNormalizedTest, RejectsBadParameters) {
  EXPECT_THROW(Resolve({{"clip", {int64_t{1}, {}}}}), ConfigError);
  EXPECT_THROW(Resolve({{"clipp", {true, {}}}}), ConfigError);
  EXPECT_NO_THROW(Resolve({{"clip", {false, {}}}}));
}

}  // namespace
}  // namespace navlab::sightlines_normalized
