#include "previous_action.h"

#include <dlfcn.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <new>
#include <string>
#include <vector>

#include "navlab/error.h"
#include "testing/allocation_counter.h"
#include "navlab/params.h"


namespace navlab::previous_action {
namespace {

using Kind = ObservationElement::Kind;

// The paper's layout for `n` sight lines: [d0, c0, d1, c1, ...], distances in
// [0, 20], colour ids in {0, 1}.
ObservationSpec SightlineSpec(int n) {
  ObservationSpec spec;
  for (int i = 0; i < n; ++i) {
    // Appending (not "d" + ...) sidesteps a false -Wrestrict in g++ 12.
    std::string d = "d", c = "c";
    d += std::to_string(i);
    c += std::to_string(i);
    spec.elements.push_back({d, Kind::kContinuous, 0.0, 20.0, 0});
    spec.elements.push_back({c, Kind::kCategorical, 0.0, 0.0, 2});
  }
  return spec;
}

EnvSpec MazeSpec() {
  EnvSpec env;
  env.name = "maze";
  env.observation = SightlineSpec(2);
  env.num_actions = 4;
  env.action_names = {"stay", "turn_right", "turn_left", "forward"};
  return env;
}

ParamSet Resolve(const std::map<std::string, UserValue>& user = {}) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

std::vector<float> Encode(ObservationEncoder& encoder,
                          const std::vector<float>& input, int action) {
  std::vector<float> out(static_cast<size_t>(encoder.output_spec().size()),
                         -7.0f);
  encoder.Encode(input, action, out);
  return out;
}

TEST(PreviousActionTest, Descriptor) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "previous_action");
  EXPECT_EQ(d.kind, PluginKind::kEncoder);
  EXPECT_TRUE(d.params.empty());
  EXPECT_TRUE(d.make_encoder);
}

TEST(PreviousActionTest, OutputSpecAppendsOneElementPerAction) {
  const EnvSpec env = MazeSpec();
  EncoderContext context{env.observation, &env};
  PreviousActionEncoder encoder(Resolve(), context);
  const ObservationSpec& out = encoder.output_spec();
  ASSERT_EQ(out.size(), 8);
  EXPECT_EQ(out.elements[0].name, "d0");
  EXPECT_EQ(out.elements[1].kind, Kind::kCategorical);  // input kept as is
  EXPECT_EQ(out.elements[2].high, 20.0);
  EXPECT_EQ(out.elements[4].name, "prev_action=stay");
  EXPECT_EQ(out.elements[7].name, "prev_action=forward");
  for (int i = 4; i < 8; ++i) {
    EXPECT_EQ(out.elements[i].kind, Kind::kContinuous);
    EXPECT_EQ(out.elements[i].low, 0.0);
    EXPECT_EQ(out.elements[i].high, 1.0);
  }
}

TEST(PreviousActionTest, NamesByIndexWithoutActionNames) {
  EnvSpec env = MazeSpec();
  env.action_names.clear();
  EncoderContext context{env.observation, &env};
  PreviousActionEncoder encoder(Resolve(), context);
  EXPECT_EQ(encoder.output_spec().elements[5].name, "prev_action=1");
}

TEST(PreviousActionTest, HandComputedOneHots) {
  const EnvSpec env = MazeSpec();
  EncoderContext context{env.observation, &env};
  PreviousActionEncoder encoder(Resolve(), context);
  const std::vector<float> obs = {3.0f, 1.0f, 12.5f, 0.0f};
  // The first observation of an episode: no previous action.
  EXPECT_EQ(Encode(encoder, obs, -1),
            (std::vector<float>{3, 1, 12.5f, 0, 0, 0, 0, 0}));
  EXPECT_EQ(Encode(encoder, obs, 0),
            (std::vector<float>{3, 1, 12.5f, 0, 1, 0, 0, 0}));
  EXPECT_EQ(Encode(encoder, obs, 2),
            (std::vector<float>{3, 1, 12.5f, 0, 0, 0, 1, 0}));
  EXPECT_EQ(Encode(encoder, obs, 3),
            (std::vector<float>{3, 1, 12.5f, 0, 0, 0, 0, 1}));
  // Back to -1 after a reset clears the old one-hot in the same buffer.
  std::vector<float> out(8);
  encoder.Encode(obs, 1, out);
  encoder.Reset();
  encoder.Encode(obs, -1, out);
  EXPECT_EQ(out, (std::vector<float>{3, 1, 12.5f, 0, 0, 0, 0, 0}));
}

TEST(PreviousActionTest, RejectsBadActionsAndSizes) {
  const EnvSpec env = MazeSpec();
  EncoderContext context{env.observation, &env};
  PreviousActionEncoder encoder(Resolve(), context);
  const std::vector<float> obs(4, 0.0f);
  std::vector<float> out(8);
  EXPECT_THROW(encoder.Encode(obs, 4, out), PluginError);
  EXPECT_THROW(encoder.Encode(obs, -2, out), PluginError);
  std::vector<float> short_out(7);
  EXPECT_THROW(encoder.Encode(obs, 0, short_out), PluginError);
}

TEST(PreviousActionTest, NeedsAnEnvironmentWithActions) {
  EnvSpec env = MazeSpec();
  EXPECT_THROW(PreviousActionEncoder(Resolve(), {env.observation, nullptr}),
               PluginError);
  env.num_actions = 0;
  EXPECT_THROW(PreviousActionEncoder(Resolve(), {env.observation, &env}),
               PluginError);
}

TEST(PreviousActionTest, ChainOfTwoAppendsTwice) {
  const EnvSpec env = MazeSpec();
  PreviousActionEncoder first(Resolve(), {env.observation, &env});
  PreviousActionEncoder second(Resolve(), {first.output_spec(), &env});
  ASSERT_EQ(second.output_spec().size(), 12);
  EXPECT_EQ(second.output_spec().elements[8].name, "prev_action=stay");
  std::vector<float> mid(8), out(12);
  const std::vector<float> obs = {1, 0, 2, 1};
  first.Encode(obs, 1, mid);
  second.Encode(mid, 1, out);
  EXPECT_EQ(out, (std::vector<float>{1, 0, 2, 1, 0, 1, 0, 0, 0, 1, 0, 0}));
}

// Loads a built plugin library through its entry point, as the host does,
// and returns its descriptor. The library stays loaded (objects it creates
// must not outlive it).
const PluginDescriptor& LoadPlugin(const std::string& file_name) {
  const std::string path =
      (std::filesystem::path(NAVLAB_PLUGIN_DIR) / file_name).string();
  void* library = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (library == nullptr) throw PluginError(dlerror());
  using Entry = const PluginAbi* (*)();
  const auto entry = reinterpret_cast<Entry>(dlsym(library, kPluginEntryPoint));
  if (entry == nullptr) throw PluginError(path + ": no entry point");
  const PluginAbi* abi = entry();
  if (abi->magic != kPluginMagic || abi->api_version != kApiVersion) {
    throw PluginError(path + ": not a plugin of this API version");
  }
  return abi->descriptor();
}

TEST(PreviousActionTest, ChainAfterTheBuiltNormalizedPlugin) {
  // The configuration most experiments use: sightlines_normalized, then
  // previous_action, the first loaded from its library as the runner does.
  const EnvSpec env = MazeSpec();
  const PluginDescriptor& normalized =
      LoadPlugin("navlab_encoder_sightlines_normalized.so");
  ASSERT_EQ(normalized.name, "sightlines_normalized");
  const ParamSet normalized_params =
      ResolveParams(normalized.name, normalized.params, normalized.presets, {});
  const auto first =
      normalized.make_encoder(normalized_params, {env.observation, &env});
  ASSERT_EQ(first->output_spec().size(), 6);
  PreviousActionEncoder second(Resolve(), {first->output_spec(), &env});
  ASSERT_EQ(second.output_spec().size(), 10);
  EXPECT_EQ(second.output_spec().elements[2].name, "c0=1");
  EXPECT_EQ(second.output_spec().elements[9].name, "prev_action=forward");

  const std::vector<float> obs = {10.0f, 1.0f, 4.0f, 0.0f};
  std::vector<float> mid(6), out(10);
  first->Encode(obs, 3, mid);
  second.Encode(mid, 3, out);
  EXPECT_EQ(out, (std::vector<float>{0.5f, 0, 1, 0.2f, 1, 0, 0, 0, 0, 1}));
  first->Encode(obs, -1, mid);
  second.Encode(mid, -1, out);
  EXPECT_EQ(out, (std::vector<float>{0.5f, 0, 1, 0.2f, 1, 0, 0, 0, 0, 0}));
}

TEST(PreviousActionTest, EncodeDoesNotAllocate) {
  const EnvSpec env = MazeSpec();
  PreviousActionEncoder encoder(Resolve(), {env.observation, &env});
  const std::vector<float> obs(4, 1.0f);
  std::vector<float> out(8);
  const long before = navlab::test_support::AllocationCount();
  for (int i = 0; i < 100; ++i) encoder.Encode(obs, i % 5 - 1, out);
  EXPECT_EQ(navlab::test_support::AllocationCount(), before);
}

TEST(PreviousActionTest, RejectsUnknownParameter) {
  EXPECT_THROW(Resolve({{"num_actions", {int64_t{4}, {}}}}), ConfigError);
}

}  // namespace
}  // namespace navlab::previous_action
