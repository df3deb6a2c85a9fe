// Loading plugins: the real ones load; deliberately broken ones are refused
// with messages that say why, naming both sides of a mismatch.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "registry.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using ::testing::AllOf;
using ::testing::HasSubstr;

const fs::path kBroken = NAVLAB_BROKEN_PLUGIN_DIR;

std::string LoadError(const fs::path& file) {
  Registry registry;
  try {
    registry.LoadFile(file);
  } catch (const PluginError& e) {
    return e.what();
  }
  return "";
}

TEST(Plugins, DefaultSearchPathFindsTheBuiltPlugins) {
  const Registry registry = Registry::LoadDefault();
  EXPECT_TRUE(registry.load_errors().empty())
      << registry.load_errors().front();
  for (const char* name : {"circular_mwm", "square_mwm", "sightlines_raw",
                           "sightlines_normalized", "previous_action", "random",
                           "oracle"}) {
    EXPECT_NE(registry.Find(name), nullptr) << name;
  }
}

TEST(Plugins, WrongApiVersionIsRefusedNamingBothVersions) {
  const std::string e = LoadError(kBroken / "bad_api/navlab_env_bad_api.so");
  EXPECT_THAT(e, AllOf(HasSubstr("API version"), HasSubstr("plugin: 999"),
                       HasSubstr(fmt::format("host: {}", kApiVersion)),
                       HasSubstr("navlab_env_bad_api.so")));
}

TEST(Plugins, MissingEntryPointIsRefused) {
  const std::string e = LoadError(kBroken / "no_entry/navlab_env_no_entry.so");
  EXPECT_THAT(e, AllOf(HasSubstr("no entry point"), HasSubstr("navlab_plugin"),
                       HasSubstr("NAVLAB_REGISTER_PLUGIN")));
}

TEST(Plugins, OtherEigenAlignmentIsRefused) {
  const std::string e =
      LoadError(kBroken / "bad_align/navlab_env_bad_align.so");
  EXPECT_THAT(e, AllOf(HasSubstr("Eigen alignment"), HasSubstr("plugin: 16/16"),
                       HasSubstr(fmt::format("host: {}/{}",
                                             EIGEN_MAX_ALIGN_BYTES,
                                             EIGEN_MAX_STATIC_ALIGN_BYTES))));
}

TEST(Plugins, ThrowingFactoryBecomesPluginErrorNamingThePlugin) {
  Registry registry;
  registry.LoadFile(kBroken / "throwing/navlab_env_throwing.so");
  try {
    registry.MakeEnv("throwing", ParamSet("throwing"), EnvContext{});
    FAIL() << "the factory should have thrown";
  } catch (const PluginError& e) {
    EXPECT_THAT(std::string(e.what()),
                AllOf(HasSubstr("`throwing`"), HasSubstr("the factory exploded")));
  }
}

TEST(Plugins, TwoPluginsWithOneNameAreAnErrorNamingBothFiles) {
  Registry registry;
  try {
    registry.LoadDirectory(kBroken / "duplicate");
    FAIL() << "a duplicate name should be an error";
  } catch (const DuplicatePluginError& e) {
    EXPECT_THAT(std::string(e.what()),
                AllOf(HasSubstr("`duplicate`"), HasSubstr("navlab_env_dup_a.so"),
                      HasSubstr("navlab_env_dup_b.so")));
  }
}

TEST(Plugins, BrokenFilesInAFolderAreSkippedAndReported) {
  Registry registry;
  registry.LoadDirectory(kBroken / "bad_api");
  registry.LoadDirectory(kBroken / "throwing");
  ASSERT_EQ(registry.load_errors().size(), 1u);
  EXPECT_THAT(registry.load_errors()[0], HasSubstr("API version"));
  EXPECT_NE(registry.Find("throwing"), nullptr);
}

TEST(Plugins, UnknownPluginNameSuggestsTheNearest) {
  const Registry registry = Registry::LoadDefault();
  try {
    registry.Get("circular_mvm", PluginKind::kEnv, {"x.toml", 3, 10});
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_THAT(std::string(e.what()),
                AllOf(HasSubstr("x.toml:3:10"), HasSubstr("circular_mwm")));
    EXPECT_EQ(e.ExitCode(), 2);
  }
}

TEST(Plugins, WrongKindIsAnError) {
  const Registry registry = Registry::LoadDefault();
  EXPECT_THROW(registry.Get("random", PluginKind::kEnv), ConfigError);
}

TEST(Plugins, ObjectsKeepTheirLibraryLoaded) {
  std::shared_ptr<Environment> env;
  {
    Registry registry = Registry::LoadDefault();
    const auto& d = *registry.Find("circular_mwm")->descriptor;
    env = registry.MakeEnv("circular_mwm",
                           ResolveParams(d.name, d.params, d.presets, {}),
                           EnvContext{1});
  }  // the registry and its library handles are gone
  StepResult r;
  env->Reset(3, r);  // would crash if the library had been unloaded
  EXPECT_EQ(r.observation.size(), 24u);
}

}  // namespace
}  // namespace navlab
