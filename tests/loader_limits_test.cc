// A loader that stays up: regression tests for every input that once
// crashed or stalled `navlab validate` or `navlab run` (and the fuzzer's
// finds, config_fuzz_test.cc), and for the limits of docs/experiments.md
// ("Limits"): nesting depth, `extends` chains, name lengths, the output
// folder's paths.
//
// Time and memory bounds: each is several times what the linear code takes
// here under ASan (docs/testing.md has the measured times) and a small
// fraction of what the quadratic or exponential code took, so they catch a
// regression without being flaky on a loaded machine.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"
#include "config.h"
#include "registry.h"
#include "validate.h"
#include "testing/cli_testing.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using Result = test_support::CliResult;
using test_support::Cli;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::StartsWith;

#if defined(__SANITIZE_ADDRESS__)
// ASan's shadow memory, redzones and quarantine (256 MB) and its slower code
constexpr double kSlowdown = 6.0;
constexpr double kMemoryFactor = 3.0;
#else
constexpr double kSlowdown = 1.0;
constexpr double kMemoryFactor = 1.0;
#endif

// A valid file of 6 lines, plus `experiment` and `env` lines in those
// tables (after line 2 and after `plugin = "circular_mwm"`).
std::string Head(const std::string& experiment = "",
                 const std::string& env = "") {
  return "[experiment]\nname = \"limits\"\n" + experiment +
         "[env]\nplugin = \"circular_mwm\"\n" + env +
         "[agent]\nplugin = \"random\"\n";
}
const std::string kHead = Head();

std::string Repeat(const std::string& s, size_t n) {
  std::string out;
  out.reserve(s.size() * n);
  for (size_t k = 0; k < n; ++k) out += s;
  return out;
}

// "a.a.a" with `n` parts.
std::string Dotted(size_t n) {
  std::string out = "a";
  for (size_t k = 1; k < n; ++k) out += ".a";
  return out;
}

std::string Numbers(size_t n, size_t first = 0) {
  std::string out = "[";
  for (size_t k = 0; k < n; ++k) {
    if (k) out += ",";
    out += std::to_string(first + k);
  }
  return out + "]";
}

double Seconds(const std::function<void()>& f) {
  const auto start = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
      .count();
}

// Resident memory now, and the peak so far, in MB.
double ResidentMb() {
  std::ifstream statm("/proc/self/statm");
  long pages = 0, resident = 0;
  statm >> pages >> resident;
  return static_cast<double>(resident) * static_cast<double>(getpagesize()) /
         1e6;
}
double PeakMb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1e3;  // KB on Linux
}

class LoaderLimitsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("navlab_loader_limits_" + std::to_string(getpid())) / info->name();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::permissions(dir_ / "locked", fs::perms::owner_all, ec);
    fs::remove_all(dir_.parent_path());
  }

  fs::path Write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    fs::create_directories(p.parent_path());
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
  Experiment Load(const std::string& text,
                  const std::vector<std::string>& sets = {},
                  bool expand = true) {
    return LoadExperiment(Write("exp.toml", text), sets, expand);
  }
  std::string ExpPath() const { return (dir_ / "exp.toml").string(); }

  fs::path dir_;
};

// The ConfigError `f` throws; a test failure if it throws nothing or
// something else.
ConfigError Catch(const std::function<void()>& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not a ConfigError: " << e.what();
    return ConfigError({}, "", "<wrong exception>");
  }
  ADD_FAILURE() << "no error thrown";
  return ConfigError({}, "", "<no error>");
}

void ExpectTooDeep(const ConfigError& e) {
  EXPECT_THAT(e.message(), HasSubstr("nested more than 64 levels deep"));
  EXPECT_THAT(e.hint(), HasSubstr("at most 64 levels"));
}

// --- nesting depth
// ------------------------------------------------------------

TEST_F(LoaderLimitsTest,
       TwentyThousandLevelTableHeaderIsRefusedWithItsLocation) {
  // once a stack overflow in toml++ and in Convert (40 KB)
  const ConfigError e =
      Catch([&] { Load(kHead + "[" + Dotted(20000) + "]\nx = 1\n"); });
  ExpectTooDeep(e);
  EXPECT_EQ(e.where().file, ExpPath());
  EXPECT_EQ(e.where().line, 7);
  EXPECT_EQ(e.where().column, 2);
  EXPECT_THAT(e.key(), StartsWith("a.a.a.a"));
  EXPECT_LE(e.key().size(), 60u);

  const ConfigError array =
      Catch([&] { Load(kHead + "[[" + Dotted(20000) + "]]\nx = 1\n"); });
  ExpectTooDeep(array);
  EXPECT_EQ(array.where().line, 7);
}

TEST_F(LoaderLimitsTest, TwentyThousandLevelDottedKeyIsRefusedWithItsLocation) {
  const ConfigError e =
      Catch([&] { Load(kHead + "[arena]\n" + Dotted(20000) + " = 1\n"); });
  ExpectTooDeep(e);
  EXPECT_EQ(e.where().line, 8);
  EXPECT_EQ(e.where().column, 1);
  // inside an inline table
  const ConfigError inline_key = Catch(
      [&] { Load(kHead + "[arena]\nx = { " + Dotted(20000) + " = 1 }\n"); });
  ExpectTooDeep(inline_key);
  EXPECT_EQ(inline_key.key(), "x");
}

TEST_F(LoaderLimitsTest, DeepInlineArraysAndTablesAreRefused) {
  // toml++ itself stops at 256 levels; ours is 64
  for (const std::string& value :
       {Repeat("[", 300) + Repeat("]", 300),
        Repeat("{ a = ", 300) + "1" + Repeat(" }", 300),
        "[\n" + Repeat("[\n", 100) + Repeat("]\n", 100) + "]"}) {
    const ConfigError e =
        Catch([&] { Load(kHead + "[arena]\nx = " + value + "\n"); });
    ExpectTooDeep(e);
    EXPECT_EQ(e.key(), "x");
  }
}

TEST_F(LoaderLimitsTest, DeepSetArgumentsAreRefused) {
  const std::string file = Write("exp.toml", kHead).string();
  // a deep key, a deep inline table, and a line break that smuggles in a
  // deep dotted key (toml++ would build it before we see two keys)
  for (const std::string& set :
       {Dotted(20000) + "=1", "env={" + Dotted(20000) + "=1}",
        "env.x=1\n" + Dotted(20000) + "=1", "env.x=" + Repeat("[", 3000)}) {
    const ConfigError e = Catch([&] { LoadExperiment(file, {set}); });
    ExpectTooDeep(e);
    EXPECT_THAT(e.where().file, StartsWith("--set "));
    EXPECT_LE(e.where().file.size(), 70u);
  }
}

TEST_F(LoaderLimitsTest, TheNestingLimitIsExact) {
  // [arena] is ignored by the loader: depth is all these files test
  const size_t under = 63;  // arena is level 1
  Load(kHead + "[arena]\n" + Dotted(under) + " = 1\n");
  Load(kHead + "[arena." + Dotted(under - 1) + "]\nx = 1\n");
  Load(kHead + "[arena]\nx = " + Repeat("[", under - 1) +
       Repeat("]", under - 1) + "\n");
  Load(kHead + "[arena]\nx = " + Repeat("[", under - 1) + "1" +
       Repeat("]", under - 1) + "\n");
  Load(kHead + "[arena]\nx = " + Repeat("{ a = ", under - 1) + "1" +
       Repeat(" }", under - 1) + "\n");
  ExpectTooDeep(
      Catch([&] { Load(kHead + "[arena]\n" + Dotted(under + 1) + " = 1\n"); }));
  ExpectTooDeep(
      Catch([&] { Load(kHead + "[arena." + Dotted(under) + "]\nx = 1\n"); }));
  ExpectTooDeep(Catch([&] {
    Load(kHead + "[arena]\nx = " + Repeat("[", under) + "1" +
         Repeat("]", under) + "\n");
  }));
  // an empty array adds no level below itself
  Load(kHead + "[arena]\n" + Dotted(under - 1) + " = []\n");
  // a --set key is as deep as its parts
  const std::string file = Write("exp.toml", kHead).string();
  LoadExperiment(file, {"arena." + Dotted(under) + "=1"});
  ExpectTooDeep(Catch(
      [&] { LoadExperiment(file, {"arena." + Dotted(under + 1) + "=1"}); }));
}

TEST_F(LoaderLimitsTest, ArraysOfTablesAddTheirLevel) {
  // [[arena.a]] then [arena.a.b]: b is level 4 (arena, a, the element, b),
  // which the text scan counts as 3: the tree is checked exactly.
  std::string text = kHead;
  std::string path = "arena";
  for (int k = 0; k < 40; ++k) {
    path += ".a";
    text += "[[" + path + "]]\nx = 1\n";
  }
  const ConfigError e = Catch([&] { Load(text); });
  ExpectTooDeep(e);
  EXPECT_EQ(e.where().file, ExpPath());
  EXPECT_GT(e.where().line, 0);
}

TEST_F(LoaderLimitsTest, BracketsAndDotsInStringsAndCommentsDoNotNest) {
  const std::string deep = Repeat("[{.", 200);
  Load(kHead + "# " + deep + "\n[arena]\n" + "a = \"" + deep + "\\\"" + deep +
       "\"  # " + deep + "\n" + "b = '" + deep + "\\'\n" + "c = \"\"\"\n" +
       deep + "\n\\\"\"\"" + deep + "\"\"\"\n" + "d = '''" + deep + "\n" +
       deep + "''''\n" + "\"" + Repeat("k.", 200) + "\" = 1\n" + "e = [\"" +
       deep + "\", '" + deep + "', # " + deep + "\n  1]\n" + "f = { \"" +
       Repeat("x.", 100) + "\" = \"" + deep + "\" }\n");
}

// --- extends -----------------------------------------------------------------

TEST_F(LoaderLimitsTest, ExtendsNamingEachFileTwiceIsLinear) {
  // f0 extends [f1, f1], f1 extends [f2, f2], ...: 2^40 loads without the
  // memo; each file is read and merged once.
  const int levels = 40;
  for (int k = 0; k + 1 < levels; ++k) {
    Write(fmt::format("f{}.toml", k),
          fmt::format("extends = [\"f{0}.toml\", \"f{0}.toml\"]\n[arena]\n"
                      "v{1} = {1}\nlast = {1}\n",
                      k + 1, k));
  }
  Write(fmt::format("f{}.toml", levels - 1), kHead + "[arena]\nlast = 99\n");
  Experiment e;
  const double seconds = Seconds([&] { e = LoadExperiment(dir_ / "f0.toml"); });
  EXPECT_LT(seconds, 5.0 * kSlowdown);
  // f0's own values come last and win
  EXPECT_THAT(e.merged_toml, HasSubstr("v0 = 0\n"));
  EXPECT_THAT(e.merged_toml, HasSubstr("v38 = 38\n"));
  EXPECT_THAT(e.merged_toml, HasSubstr("last = 0\n"));
}

TEST_F(LoaderLimitsTest, ADiamondMergesAsBefore) {
  // a extends [b, c]; b and c extend d: d, then b over it, then d again and
  // c over that, then a.
  Write("d.toml",
        Head("", "radius = 8.0\nmax_steps = 100\nplatform_radius = 0.5\n"));
  Write("b.toml", "extends = \"d.toml\"\n[env]\nmax_steps = 200\n");
  Write("c.toml", "extends = \"d.toml\"\n[env]\nplatform_radius = 0.6\n");
  const Experiment e =
      Load("extends = [\"b.toml\", \"c.toml\"]\n[env]\nradius = 9.0\n");
  ASSERT_EQ(e.trials.size(), 1u);
  const auto& params = e.trials[0].env.params;
  EXPECT_EQ(params.at("radius").value, ParamValue(9.0));
  EXPECT_EQ(params.at("radius").where.file, ExpPath());
  // c's copy of d came after b: d's max_steps again
  EXPECT_EQ(params.at("max_steps").value, ParamValue(int64_t{100}));
  EXPECT_EQ(params.at("max_steps").where.file, (dir_ / "d.toml").string());
  EXPECT_EQ(params.at("platform_radius").value, ParamValue(0.6));
  EXPECT_EQ(params.at("platform_radius").where.file,
            (dir_ / "c.toml").string());
}

TEST_F(LoaderLimitsTest, CyclesAreFoundThroughADiamond) {
  Write("d.toml", "extends = \"exp.toml\"\n");
  Write("b.toml", "extends = \"d.toml\"\n");
  Write("c.toml", "extends = \"d.toml\"\n");
  const ConfigError e =
      Catch([&] { Load("extends = [\"c.toml\", \"b.toml\"]\n"); });
  EXPECT_THAT(e.message(), HasSubstr("`extends` cycle"));
  EXPECT_EQ(e.where().file, (dir_ / "d.toml").string());
}

TEST_F(LoaderLimitsTest, ExtendsChainsAndListsAreBounded) {
  for (int k = 0; k < 70; ++k) {
    Write(fmt::format("g{}.toml", k),
          fmt::format("extends = \"g{}.toml\"\n", k + 1));
  }
  Write("g70.toml", kHead);
  const ConfigError deep = Catch([&] { LoadExperiment(dir_ / "g0.toml"); });
  EXPECT_THAT(deep.message(), HasSubstr("more than 64 files deep"));
  EXPECT_EQ(deep.where().file, (dir_ / "g63.toml").string());
  LoadExperiment(dir_ / "g7.toml");  // 64 files

  std::string names;
  for (int k = 0; k < 65; ++k)
    names += (k ? ", " : "") + std::string("\"g70.toml\"");
  const ConfigError wide = Catch([&] { Load("extends = [" + names + "]\n"); });
  EXPECT_THAT(wide.message(), HasSubstr("names 65 files, more than 64"));
}

// --- linear in the input
// -------------------------------------------------------

TEST_F(LoaderLimitsTest, TwentyThousandSeedsDoNotCopyTheSeedList) {
  // Each trial held a copy of the whole seed list: 20,000 seeds took 3.2 GB.
  const double before = ResidentMb();
  const Experiment e = Load(
      "[experiment]\nname = \"s\"\nseeds = " + Numbers(20000) +
      "\n[env]\nplugin = \"circular_mwm\"\n[agent]\nplugin = \"random\"\n");
  ASSERT_EQ(e.trials.size(), 20000u);
  for (const TrialConfig& t : e.trials) {
    ASSERT_EQ(t.experiment.seeds, std::vector<uint64_t>{t.seed});
    ASSERT_LE(t.experiment.seeds.capacity(), 1u) << t.id;
  }
  EXPECT_EQ(e.trials[19999].id, "seed_19999");
  ASSERT_EQ(e.groups.size(), 1u);
  EXPECT_EQ(e.groups[0].seeds.size(), 20000u);
  EXPECT_LT(PeakMb() - before, 200.0 * kMemoryFactor);
}

TEST_F(LoaderLimitsTest, AMillionSeedsValidateInSecondsAndLittleMemory) {
  const Registry registry = Registry::LoadDefault();
  const fs::path file = Write(
      "exp.toml", "[experiment]\nname = \"s\"\nseeds = " + Numbers(1000000) +
                      "\n[env]\nplugin = "
                      "\"circular_mwm\"\n[agent]\nplugin = \"random\"\n");
  const double before = ResidentMb();
  const double seconds = Seconds([&] {
    const Experiment e = LoadExperiment(file, {}, /*expand=*/false);
    EXPECT_EQ(e.trial_count, 1000000u);
    EXPECT_TRUE(e.trials.empty());
    ValidateTrials(registry, e);
    CheckOutputFolder(e, dir_ / "out", true);
  });
  EXPECT_LT(seconds, 20.0 * kSlowdown);
  EXPECT_LT(PeakMb() - before, 600.0 * kMemoryFactor);
}

TEST_F(LoaderLimitsTest, AMillionAndOneSweepValuesAreCheckedInLinearTime) {
  // The repeat check compared every value with every other: minutes.
  const std::string head = kHead + "[sweep]\n\"env.max_steps\" = ";
  ConfigError e({}, "", "");
  double seconds = Seconds(
      [&] { e = Catch([&] { Load(head + Numbers(1000001, 1) + "\n"); }); });
  EXPECT_THAT(e.message(), HasSubstr("more than 1000000 points"));
  EXPECT_LT(seconds, 30.0 * kSlowdown);
  // a repeat at the very end is found, at its location
  std::string values = Numbers(1000000, 1);
  values.back() = ',';
  values += "1]";
  seconds = Seconds([&] { e = Catch([&] { Load(head + values + "\n"); }); });
  EXPECT_THAT(e.message(), HasSubstr("lists 1 twice"));
  EXPECT_EQ(e.where().line, 8);
  EXPECT_EQ(e.where().column, static_cast<int>(head.size() - head.rfind('\n')) +
                                  static_cast<int>(values.size()) - 2);
  EXPECT_LT(seconds, 30.0 * kSlowdown);
  // a million times the same value: the second is the repeat
  seconds = Seconds([&] {
    e = Catch([&] { Load(head + "[" + Repeat("7,", 1000000) + "7]\n"); });
  });
  EXPECT_THAT(e.message(), HasSubstr("lists 7 twice"));
  EXPECT_EQ(e.where().column,
            static_cast<int>(head.size() - head.rfind('\n')) + 3);
  EXPECT_LT(seconds, 30.0 * kSlowdown);
  // 0.0 and -0.0 are one value; NaNs equal nothing, so their folders clash
  e = Catch([&] { Load(kHead + "[sweep]\n\"env.x\" = [0.0, -0.0]\n"); });
  EXPECT_THAT(e.message(), HasSubstr("twice"));
  e = Catch([&] { Load(kHead + "[sweep]\n\"env.x\" = [nan, nan]\n"); });
  EXPECT_THAT(e.message(), HasSubstr("share the folder"));
}

TEST_F(LoaderLimitsTest, LargeTablesMergeInLinearTime) {
  // 100,000 keys in a base and in the file that extends it: merging looked
  // every key up in a list
  std::string base = kHead + "[arena]\n";
  std::string child = "extends = \"base.toml\"\n[arena]\n";
  for (int k = 0; k < 100000; ++k) {
    base += fmt::format("k{} = {}\n", k, k);
    child += fmt::format("k{} = {}\n", 2 * k, k);
  }
  Write("base.toml", base);
  Experiment e;
  const double seconds = Seconds([&] { e = Load(child); });
  EXPECT_LT(seconds, 10.0 * kSlowdown);
  EXPECT_THAT(e.merged_toml, HasSubstr("\nk99998 = 49999\n"));
}

TEST_F(LoaderLimitsTest, ALongSetValueIsNotCopiedIntoEveryElement) {
  // Every element of a --set value was located at "--set <the whole
  // argument>": 100,000 elements took 38 s and gigabytes (a fuzzer's find).
  const std::string file = Write("exp.toml", kHead).string();
  const std::string seeds = Numbers(100000);
  Experiment e;
  const double seconds = Seconds(
      [&] { e = LoadExperiment(file, {"experiment.seeds=" + seeds}, false); });
  EXPECT_EQ(e.trial_count, 100000u);
  EXPECT_LT(seconds, 5.0 * kSlowdown);
  const ConfigError bad = Catch([&] {
    LoadExperiment(
        file,
        {"experiment.seeds=" + seeds.substr(0, seeds.size() - 1) + ",-1]"});
  });
  EXPECT_THAT(bad.where().file, StartsWith("--set experiment.seeds=[0,1,2"));
  EXPECT_LE(bad.where().file.size(), 70u);
}

TEST_F(LoaderLimitsTest, VariantsThatReplaceSeedsDoNotCopyTheFilesSeeds) {
  // 2,000 variants over a file with 100,000 seeds, each replacing them
  std::string text = "[experiment]\nname = \"v\"\nseeds = " + Numbers(100000) +
                     "\n[env]\nplugin = \"circular_mwm\"\n[agent]\nplugin = "
                     "\"random\"\n";
  for (int k = 0; k < 2000; ++k) {
    text += fmt::format(
        "[[variant]]\nname = \"v{}\"\nexperiment.seeds = [{}]\n", k, k);
  }
  Experiment e;
  const double seconds = Seconds([&] { e = Load(text); });
  EXPECT_EQ(e.trial_count, 2000u);
  EXPECT_EQ(e.trials[1999].id, "v1999/seed_1999");
  EXPECT_LT(seconds, 10.0 * kSlowdown);
}

// --- names and folders
// -------------------------------------------------------------

TEST_F(LoaderLimitsTest, A300CharacterVariantNameIsRefusedAtItsLine) {
  // validate accepted it; run failed on it after writing files
  const std::string name(300, 'v');
  const fs::path file =
      Write("exp.toml", kHead +
                            "[[variant]]\nname = \"ok\"\n[[variant]]\n"
                            "name = \"" +
                            name + "\"\n");
  const ConfigError e = Catch([&] { LoadExperiment(file); });
  EXPECT_EQ(e.where().line, 10);
  EXPECT_EQ(e.where().column, 8);
  EXPECT_EQ(e.key(), "variant.1.name");
  EXPECT_THAT(e.message(), HasSubstr("is 300 bytes long"));
  EXPECT_THAT(e.message(), HasSubstr("at most 255 bytes"));

  const Result validate = Cli({"validate", file.string()});
  EXPECT_EQ(validate.code, 2);
  EXPECT_THAT(validate.err,
              HasSubstr(file.string() + ":10:8: error: variant name"));
  const Result run =
      Cli({"run", file.string(), "--out", (dir_ / "out").string()});
  EXPECT_EQ(run.code, 2);
  EXPECT_FALSE(fs::exists(dir_ / "out"));

  const ConfigError experiment = Catch([&] {
    Load("[experiment]\nname = \"" + name + "\"\n[env]\nplugin = \"x\"\n");
  });
  EXPECT_EQ(experiment.key(), "experiment.name");
  EXPECT_THAT(experiment.message(), HasSubstr("at most 255 bytes"));
}

TEST_F(LoaderLimitsTest, A255ByteVariantNameRuns) {
  const fs::path file =
      Write("exp.toml", Head("episodes = 1\n") + "[[variant]]\nname = \"" +
                            std::string(255, 'v') + "\"\n");
  const std::string kOut = (dir_ / "out").string();
  EXPECT_EQ(Cli({"validate", file.string(), "--out", kOut}).code, 0);
  const Result run = Cli({"run", file.string(), "--out", kOut, "--quiet"});
  EXPECT_EQ(run.code, 0) << run.err;
  EXPECT_TRUE(fs::exists(dir_ / "out" / std::string(255, 'v') / "seed_0" /
                         "episodes.csv"));
}

TEST_F(LoaderLimitsTest, ValidateChecksTheOutputFolder) {
  const fs::path file = Write("exp.toml", kHead);
  const fs::path plain = Write("plain.txt", "not a folder");
  Result r =
      Cli({"validate", file.string(), "--out", (plain / "sub").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("--out"), HasSubstr("is not a folder")));
  r = Cli({"validate", file.string(), "--out", plain.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("exists and is not a folder"));

  // a folder name longer than NAME_MAX, a path longer than PATH_MAX
  r = Cli({"validate", file.string(), "--out",
           (dir_ / std::string(300, 'n')).string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err,
              HasSubstr("300 bytes long, over the file system's limit of 255"));
  fs::path deep = dir_;
  for (int k = 0; k < 20; ++k) deep /= std::string(200, 'd');
  r = Cli({"validate", file.string(), "--out", deep.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("(PATH_MAX)"));

  // [experiment].output is located in the file
  const fs::path located = Write(
      "located.toml", Head("output = \"" + (plain / "sub").string() + "\"\n"));
  r = Cli({"validate", located.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr(located.string() + ":3:10: error: cannot make "
                                                  "output folder"));
  // run refuses the same before writing anything
  r = Cli({"run", located.string()});
  EXPECT_EQ(r.code, 2);

  // a folder that is not writable (root may write anywhere but on a
  // read-only mount)
  const fs::path locked = dir_ / "locked";
  fs::create_directories(locked);
  fs::permissions(locked, fs::perms::owner_read | fs::perms::owner_exec);
  r = Cli({"validate", file.string(), "--out", (locked / "out").string()});
  if (geteuid() != 0) {
    EXPECT_EQ(r.code, 2);
    EXPECT_THAT(r.err, HasSubstr("is not writable"));
  }
  EXPECT_EQ(
      Cli({"validate", file.string(), "--out", (dir_ / "new/out").string()})
          .code,
      0);
}

// --- validation
// ----------------------------------------------------------------------

TEST_F(LoaderLimitsTest, APlatformCrossCheckNamesItsValueAndSweepPoint) {
  // platform_max_distance is at its default; the swept radius makes it too
  // large. The message had no location and named no sweep point.
  const fs::path file =
      Write("exp.toml", Head("seeds = [0, 1]\n") +
                            "[sweep]\n\"env.radius\" = [10.0, 3.0]\n");
  const Result r = Cli({"validate", file.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr(file.string() +
                                     ":9:23: error: "
                                     "circular_mwm.platform_max_distance"),
                           HasSubstr("(sweep point env.radius=3.0, trial "
                                     "env.radius=3.0/seed_0)"),
                           HasSubstr("hint: ")));
  // with variants, and no swept value: at the plugin's name, naming the
  // variant
  const fs::path variants =
      Write("variants.toml", kHead +
                                 "[[variant]]\nname = \"big\"\n"
                                 "[[variant]]\nname = \"small\"\n"
                                 "env.radius = 3.0\n");
  const Result v = Cli({"validate", variants.string()});
  EXPECT_EQ(v.code, 2);
  EXPECT_THAT(v.err,
              AllOf(HasSubstr(variants.string() + ":4:10:"),
                    HasSubstr("(variant \"small\", trial small/seed_0)")));
}

TEST_F(LoaderLimitsTest, ValidateBuildsEachConfigurationOnce) {
  // 3,000 trials of the paper's transformer: each agent was built, > 90 s
  const fs::path paper =
      fs::path(NAVLAB_SOURCE_DIR) / "experiments/paper/paper.toml";
  Result r;
  const double seconds = Seconds([&] {
    r = Cli({"validate", paper.string(), "--set",
             "experiment.seeds=" + Numbers(1000)});
  });
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("3000 trial(s)"));
  EXPECT_THAT(r.out, HasSubstr("  agent.context_length=75/seed_999  "));
  EXPECT_LT(seconds, 10.0 * kSlowdown);

  // a value that only building finds, at the last sweep point, is still
  // found (a phase that changes the observation layout)
  const fs::path bad = Write(
      "bad.toml", Head("seeds = " + Numbers(100) + "\n") +
                      "[sweep]\n\"env.num_sight_lines\" = [12, 6]\n"
                      "[[phase]]\nname = \"a\"\nepisodes = 1\n[[phase]]\n"
                      "name = \"b\"\nepisodes = 1\nenv.num_sight_lines = 12\n");
  r = Cli({"validate", bad.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("not the agent's inputs"),
                           HasSubstr("sweep point env.num_sight_lines=6, trial "
                                     "env.num_sight_lines=6/seed_0")));
}

TEST_F(LoaderLimitsTest, RunStillChecksEveryTrialBeforeWriting) {
  // a bad value at the last sweep point stops the run before any file
  const fs::path file =
      Write("exp.toml", Head("episodes = 1\nseeds = [0, 1]\n") +
                            "[sweep]\n\"env.radius\" = [10.0, 3.0]\n");
  const Result r =
      Cli({"run", file.string(), "--out", (dir_ / "out").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("sweep point env.radius=3.0"));
  EXPECT_FALSE(fs::exists(dir_ / "out"));
}

TEST_F(LoaderLimitsTest, ReplayRefusesAnEmptyActionList) {
  Result r = Cli({"replay", "circular_mwm", "--actions", ""});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("--actions lists no action"),
                           HasSubstr("hint: "), HasSubstr("[0, 4)")));
  EXPECT_TRUE(r.out.empty());
  const fs::path empty = Write("actions.txt", " ,\n");
  r = Cli({"replay", "circular_mwm", "--actions", "@" + empty.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err,
              HasSubstr("actions file " + empty.string() + " lists no action"));
}

}  // namespace
}  // namespace navlab
