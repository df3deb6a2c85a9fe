// Loading plugins: the real ones load; deliberately broken ones are refused
// with messages that say why, naming both sides of a mismatch.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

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
      << registry.load_errors().front().Message();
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
  EXPECT_THAT(registry.load_errors()[0].Message(), HasSubstr("API version"));
  EXPECT_NE(registry.Find("throwing"), nullptr);
}

// --- files that would end the host if it opened them in-process --------------

// A temporary plugin folder, removed at the end of the test.
class PluginFolder {
 public:
  PluginFolder() {
    dir_ = fs::temp_directory_path() /
           fmt::format(
               "navlab_plugins_test_{}_{}", getpid(),
               ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  ~PluginFolder() { fs::remove_all(dir_); }
  const fs::path& dir() const { return dir_; }
  fs::path operator/(const std::string& name) const { return dir_ / name; }

 private:
  fs::path dir_;
};

TEST(Plugins, AnEntryPointThatIsAVariableIsRefusedWithoutCallingIt) {
  const std::string e =
      LoadError(kBroken / "data_entry/navlab_env_data_entry.so");
  EXPECT_THAT(e, AllOf(HasSubstr("navlab_env_data_entry.so"),
                       HasSubstr("`navlab_plugin` is a data symbol"),
                       HasSubstr("NAVLAB_REGISTER_PLUGIN")));
}

TEST(Plugins, ALibraryThatCrashesWhileLoadingIsSkippedAndTheRestLoads) {
  Registry registry;
  registry.AddDirectory(kBroken / "abort_at_load");
  registry.AddDirectory(kBroken / "segfault_at_load");
  registry.AddDirectory(kBroken / "throwing");
  registry.LoadAll();  // would end this process without the child processes
  ASSERT_EQ(registry.load_errors().size(), 2u);
  const LoadFailure& abort = registry.load_errors()[0];
  EXPECT_EQ(abort.file.filename(), "navlab_env_abort_at_load.so");
  EXPECT_THAT(abort.reason, AllOf(HasSubstr("crashed while being loaded"),
                                  HasSubstr("SIGABRT")));
  EXPECT_THAT(abort.hint, HasSubstr("static constructor"));
  // SIGSEGV; under AddressSanitizer, its report and exit code 1
  const LoadFailure& segfault = registry.load_errors()[1];
  EXPECT_EQ(segfault.file.filename(), "navlab_env_segfault_at_load.so");
  EXPECT_THAT(segfault.reason, HasSubstr("while being loaded"));
  EXPECT_NE(registry.Find("throwing"), nullptr);
  EXPECT_EQ(registry.Find("abort_at_load"), nullptr);
}

TEST(Plugins, EntriesThatAreNoFilesAreSkippedWithTheReason) {
  const PluginFolder folder;
  fs::create_symlink("navlab_env_loop.so", folder / "navlab_env_loop.so");
  fs::create_symlink("navlab_env_pong.so", folder / "navlab_env_ping.so");
  fs::create_symlink("navlab_env_ping.so", folder / "navlab_env_pong.so");
  fs::create_symlink("no_such_file.so", folder / "navlab_env_gone.so");
  fs::create_directories(folder / "navlab_env_folder.so");
  ASSERT_EQ(::mkfifo((folder / "navlab_env_fifo.so").c_str(), 0600), 0);
  // a working plugin beside them, and a file of another name (not a plugin)
  fs::create_symlink(kBroken / "throwing/navlab_env_throwing.so",
                     folder / "navlab_env_throwing.so");
  fs::create_symlink("self.so", folder / "self.so");

  Registry registry;
  registry.AddDirectory(folder.dir());
  std::map<std::string, std::string> reasons;
  for (const LoadFailure& f : registry.load_errors()) {
    reasons[f.file.filename().string()] = f.reason;
  }
  EXPECT_EQ(reasons.size(), 6u);
  EXPECT_THAT(reasons["navlab_env_loop.so"], HasSubstr("symlink loop"));
  EXPECT_THAT(reasons["navlab_env_ping.so"], HasSubstr("symlink loop"));
  EXPECT_THAT(reasons["navlab_env_pong.so"], HasSubstr("symlink loop"));
  EXPECT_THAT(
      reasons["navlab_env_gone.so"],
      AllOf(HasSubstr("dangling symlink"), HasSubstr("no_such_file.so")));
  EXPECT_THAT(reasons["navlab_env_folder.so"], HasSubstr("folder"));
  EXPECT_THAT(reasons["navlab_env_fifo.so"], HasSubstr("FIFO"));
  registry.LoadAll();
  EXPECT_EQ(registry.load_errors().size(), 6u);
  EXPECT_NE(registry.Find("throwing"), nullptr);
}

TEST(Plugins, LoadOpensOnlyTheFilesOfTheNamedPlugins) {
  Registry registry;
  registry.AddDirectory(kBroken / "abort_at_load");
  registry.AddDirectory(kBroken / "data_entry");
  registry.AddDirectory(kBroken / "throwing");
  registry.Load({{PluginKind::kEnv, "throwing"}});
  EXPECT_NE(registry.Find("throwing"), nullptr);
  EXPECT_TRUE(registry.load_errors().empty())
      << registry.load_errors().front().Message();
}

TEST(Plugins, GetOfAPluginWhoseFileFailedSaysWhyWithTheLocation) {
  for (const char* name : {"abort_at_load", "data_entry"}) {
    SCOPED_TRACE(name);
    Registry registry;
    registry.AddDirectory(kBroken / name);
    std::vector<std::string> reported;
    registry.set_on_skip(
        [&](const LoadFailure& f) { reported.push_back(f.Message()); });
    registry.Load({{PluginKind::kEnv, name}});
    EXPECT_TRUE(reported.empty())
        << "a needed file is the error, not a warning";
    try {
      registry.Get(name, PluginKind::kEnv, {"x.toml", 4, 10});
      FAIL() << "expected a ConfigError";
    } catch (const ConfigError& e) {
      EXPECT_EQ(e.ExitCode(), 2);
      EXPECT_THAT(
          std::string(e.what()),
          AllOf(HasSubstr("x.toml:4:10"), HasSubstr(fmt::format("`{}`", name)),
                HasSubstr(fmt::format("navlab_env_{}.so", name)),
                HasSubstr("hint:")));
    }
  }
}

TEST(Plugins, APluginInAFileNamedOtherwiseIsFoundByLoadingEveryFile) {
  const PluginFolder folder;
  fs::create_symlink(kBroken / "throwing/navlab_env_throwing.so",
                     folder / "navlab_env_renamed.so");
  Registry registry;
  registry.AddDirectory(folder.dir());
  registry.Load({{PluginKind::kEnv, "throwing"}});
  EXPECT_NE(registry.Find("throwing"), nullptr);
}

TEST(Plugins, TheSameFileThroughTwoFoldersIsLoadedOnce) {
  const PluginFolder folder;
  fs::create_symlink(kBroken / "throwing/navlab_env_throwing.so",
                     folder / "navlab_env_throwing.so");
  Registry registry;
  registry.AddDirectory(kBroken / "throwing");
  registry.AddDirectory(folder.dir());
  EXPECT_NO_THROW(registry.LoadAll());
  EXPECT_NE(registry.Find("throwing"), nullptr);
}

TEST(Plugins, GetBeforeLoadIsAProgrammingErrorNotAMissingPlugin) {
  const Registry registry = Registry::FindDefault();
  EXPECT_THROW(registry.Get("circular_mwm", PluginKind::kEnv), PluginError);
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
