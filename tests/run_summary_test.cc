// The summary table at the end of `navlab run` (run_summary.h), on run
// folders written by hand with known values: the t quantiles, the means and
// interval half-widths, the grouping (platform sweep keys pooled with the
// seeds), the last learning phase's last 100 episodes, the last probe, and
// trials that are missing.
#include "run_summary.h"

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "navlab/error.h"
#include "run_folder.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;

// t_{0.975, df} from a printed table (e.g. NIST/SEMATECH e-Handbook 1.3.6.7.2).
TEST(StudentT975Test, MatchesTheTable) {
  const std::vector<std::pair<int, double>> table = {
      {1, 12.706205}, {2, 4.302653},  {3, 3.182446},  {5, 2.570582},
      {10, 2.228139}, {30, 2.042272}, {100, 1.983972}};
  for (const auto& [df, t] : table) EXPECT_NEAR(StudentT975(df), t, 1e-6) << df;
  EXPECT_THROW(StudentT975(0), Error);
}

TEST(MeanWithIntervalTest, MeanAndHalfWidth) {
  const std::vector<double> v = {1.0, 2.0, 6.0};  // mean 3, s = sqrt(7)
  const MeanInterval m = MeanWithInterval(v);
  EXPECT_EQ(m.n, 3);
  EXPECT_DOUBLE_EQ(m.mean, 3.0);
  EXPECT_NEAR(m.half_width, 4.302653 * std::sqrt(7.0) / std::sqrt(3.0), 1e-5);
  const std::vector<double> one = {0.25};
  const MeanInterval single = MeanWithInterval(one);
  EXPECT_EQ(single.n, 1);
  EXPECT_DOUBLE_EQ(single.mean, 0.25);
  EXPECT_TRUE(std::isnan(single.half_width));
  EXPECT_TRUE(std::isnan(MeanWithInterval({}).mean));
}

TEST(PlatformKeysTest, SweepKeysThatNameAPlatform) {
  EXPECT_EQ(PlatformKeys({"agent.lr", "env.platform_polar", "env.plugin"}),
            (std::vector<std::string>{"env.platform_polar"}));
  EXPECT_EQ(
      PlatformKeys({"env.platform_seed", "env.platform_radius"}),
      (std::vector<std::string>{"env.platform_seed", "env.platform_radius"}));
  EXPECT_TRUE(PlatformKeys({"agent.lr"}).empty());
}

// One trial of a synthetic run: its values in the phases the summary reads.
struct FakeTrial {
  std::string id, variant, lr, platform, seed;
  run_folder::TrialStatus::State state =
      run_folder::TrialStatus::State::kComplete;
  int successes = 0;          // of the last 100 reversal episodes
  double latency = 0.0;       // of each of them
  std::vector<double> probe;  // target_quadrant_share of probe_2's episodes
};

class RunSummaryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        fs::temp_directory_path() /
        ("navlab_summary_" +
         std::string(
             ::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  static constexpr const char* kPhases = R"([[phase]]
name = "acquisition"
episodes = 5

[[phase]]
name = "probe"
episodes = 2
learn = false

[[phase]]
name = "reversal"
episodes = 150

[[phase]]
name = "probe_2"
episodes = 4
greedy = true
)";

  // Writes trials.csv and each trial's files. Phases: acquisition (learns;
  // ignored: a later phase learns), probe (ignored: a later one does not
  // learn), reversal (150 episodes: the first 50 fail with latency 999 and
  // are not among the last 100), probe_2 (greedy).
  void WriteRun(const std::vector<FakeTrial>& trials) {
    std::ofstream index(dir_ / "trials.csv");
    index << "trial,variant,agent.lr,env.platform_polar,seed,env,agent,path\n";
    for (const FakeTrial& t : trials) {
      index << t.id << "," << t.variant << "," << t.lr << ",\"" << t.platform
            << "\"," << t.seed << ",circular_mwm,dtqn," << t.id
            << "/episodes.csv\n";
      const fs::path d = dir_ / t.id;
      fs::create_directories(d);
      if (t.state == run_folder::TrialStatus::State::kNotStarted) continue;
      run_folder::TrialStatus status;
      status.state = t.state;
      status.episodes = 161;
      status.episodes_done =
          t.state == run_folder::TrialStatus::State::kComplete ? 161 : 60;
      run_folder::WriteTrialStatus(d, status);
      std::ofstream(d / "resolved.toml") << "[experiment]\nname = \"fake\"\n\n"
                                         << kPhases;
      // a partial or failed trial's rows must not count: give it an
      // episodes.csv anyway, with values that would show
      std::ofstream e(d / "episodes.csv");
      e << "episode,phase,steps,return,success,latency,target_quadrant_share,"
           "strategy\n";
      int k = 0;
      for (int i = 0; i < 5; ++i)
        e << k++ << ",acquisition,9,0,0,999,0.9,direct\n";
      for (int i = 0; i < 2; ++i) e << k++ << ",probe,9,0,0,999,0.9,direct\n";
      for (int i = 0; i < 50; ++i)
        e << k++ << ",reversal,9,0,0,999,0.9,direct\n";
      for (int i = 0; i < 100; ++i) {
        e << k++ << ",reversal,9,0," << (i < t.successes ? 1 : 0) << ","
          << t.latency << ",0.9,direct\n";
      }
      for (double q : t.probe)
        e << k++ << ",probe_2,9,0,0,60," << q << ",direct\n";
      e << k++ << ",probe_2,9,0,0,60,NaN,direct\n";  // a NaN is left out
    }
  }

  fs::path dir_;
};

// The half-width of the 95% t interval of `v`, from the table's quantile.
double HalfWidth(const std::vector<double>& v, double t) {
  double mean = 0.0;
  for (double x : v) mean += x / static_cast<double>(v.size());
  double ss = 0.0;
  for (double x : v) ss += (x - mean) * (x - mean);
  return t * std::sqrt(ss / static_cast<double>(v.size() - 1)) /
         std::sqrt(static_cast<double>(v.size()));
}

std::string Fixed(double v, int decimals) {
  return fmt::format("{:.{}f}", v, decimals);
}

std::vector<std::string> Words(const std::string& line) {
  std::istringstream in(line);
  std::vector<std::string> words;
  for (std::string w; in >> w;) words.push_back(w);
  return words;
}

TEST_F(RunSummaryTest, GroupsPoolPlatformsAndSeedsAndCountMissingTrials) {
  using State = run_folder::TrialStatus::State;
  WriteRun({
      // a, lr 0.1: three trials over two platforms and two seeds
      {"a/p1/s0",
       "a",
       "0.1",
       "[0.1, 1.5]",
       "0",
       State::kComplete,
       50,
       10.0,
       {0.1, 0.3}},
      {"a/p2/s0",
       "a",
       "0.1",
       "[0.2, 1.5]",
       "0",
       State::kComplete,
       60,
       20.0,
       {0.3, 0.3}},
      {"a/p1/s1",
       "a",
       "0.1",
       "[0.1, 1.5]",
       "1",
       State::kComplete,
       70,
       30.0,
       {0.4, 0.4}},
      // a, lr 0.2: two trials
      {"a2/p1/s0",
       "a",
       "0.2",
       "[0.1, 1.5]",
       "0",
       State::kComplete,
       20,
       40.0,
       {0.5}},
      {"a2/p2/s0",
       "a",
       "0.2",
       "[0.2, 1.5]",
       "0",
       State::kComplete,
       40,
       60.0,
       {0.7}},
      // b, lr 0.1: one of two complete
      {"b/p1/s0",
       "b",
       "0.1",
       "[0.1, 1.5]",
       "0",
       State::kComplete,
       90,
       5.0,
       {0.8}},
      {"b/p2/s0",
       "b",
       "0.1",
       "[0.2, 1.5]",
       "0",
       State::kNotStarted,
       0,
       0.0,
       {}},
      // b, lr 0.2: none complete
      {"b2/p1/s0",
       "b",
       "0.2",
       "[0.1, 1.5]",
       "0",
       State::kFailed,
       100,
       1.0,
       {1.0}},
      {"b2/p2/s0",
       "b",
       "0.2",
       "[0.2, 1.5]",
       "0",
       State::kPartial,
       100,
       1.0,
       {1.0}},
  });
  const RunSummary s = SummarizeRun(dir_);
  EXPECT_EQ(s.trials, 9);
  EXPECT_EQ(s.complete, 6);
  EXPECT_EQ(s.failed, 1);
  EXPECT_EQ(s.partial, 1);
  EXPECT_EQ(s.not_started, 1);
  EXPECT_EQ(s.label_columns, (std::vector<std::string>{"variant", "agent.lr"}));
  EXPECT_EQ(s.platform_key, "env.platform_polar");
  EXPECT_EQ(s.learning_phases, (std::vector<std::string>{"reversal"}));
  EXPECT_EQ(s.probe_phases, (std::vector<std::string>{"probe_2"}));
  ASSERT_EQ(s.groups.size(), 4u);

  const SummaryGroup& a1 = s.groups[0];
  EXPECT_EQ(a1.labels, (std::vector<std::string>{"a", "0.1"}));
  EXPECT_EQ(a1.trials, 3);
  EXPECT_EQ(a1.complete, 3);
  EXPECT_EQ(a1.success.n, 3);
  EXPECT_NEAR(a1.success.mean, 0.6, 1e-12);
  EXPECT_NEAR(a1.success.half_width, HalfWidth({0.5, 0.6, 0.7}, 4.302653),
              1e-6);
  EXPECT_NEAR(a1.latency.mean, 20.0, 1e-12);
  EXPECT_NEAR(a1.latency.half_width, HalfWidth({10, 20, 30}, 4.302653), 1e-5);
  // per trial the mean of its probe episodes (NaN left out): 0.2, 0.3, 0.4
  EXPECT_NEAR(a1.probe_share.mean, 0.3, 1e-12);
  EXPECT_NEAR(a1.probe_share.half_width, HalfWidth({0.2, 0.3, 0.4}, 4.302653),
              1e-6);

  const SummaryGroup& a2 = s.groups[1];
  EXPECT_EQ(a2.labels, (std::vector<std::string>{"a", "0.2"}));
  EXPECT_NEAR(a2.success.mean, 0.3, 1e-12);
  EXPECT_NEAR(a2.success.half_width, HalfWidth({0.2, 0.4}, 12.706205), 1e-6);
  EXPECT_NEAR(a2.latency.mean, 50.0, 1e-12);
  EXPECT_NEAR(a2.probe_share.mean, 0.6, 1e-12);

  const SummaryGroup& b1 = s.groups[2];
  EXPECT_EQ(b1.trials, 2);
  EXPECT_EQ(b1.complete, 1);
  EXPECT_NEAR(b1.success.mean, 0.9, 1e-12);
  EXPECT_TRUE(std::isnan(b1.success.half_width));  // one trial: no interval

  const SummaryGroup& b2 = s.groups[3];
  EXPECT_EQ(b2.complete, 0);
  EXPECT_EQ(b2.success.n, 0);
  EXPECT_TRUE(std::isnan(b2.success.mean));

  const std::string text = FormatRunSummary(s);
  EXPECT_THAT(
      text,
      HasSubstr("6 of 9 trial(s) complete, 3 missing (1 failed, 1 partial, "
                "1 not started)"));
  EXPECT_THAT(text, HasSubstr("last 100 episodes of phase \"reversal\""));
  EXPECT_THAT(text, HasSubstr("phase \"probe_2\""));
  EXPECT_THAT(
      text,
      HasSubstr("pooled with the seeds: the platforms, env.platform_polar"));
  EXPECT_EQ(text.find('\r'), std::string::npos);
  EXPECT_EQ(text.back(), '\n');
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_GE(lines.size(), 5u);
  const std::vector<std::string> rows(lines.end() - 4, lines.end());
  const std::string header = lines[lines.size() - 5];
  EXPECT_EQ(Words(header), (std::vector<std::string>{
                               "variant", "agent.lr", "trials", "success",
                               "latency", "target", "quadrant"}));
  EXPECT_EQ(Words(rows[0]),
            (std::vector<std::string>{
                "a", "0.1", "3", "0.600", "+-",
                Fixed(HalfWidth({0.5, 0.6, 0.7}, 4.302653), 3), "20.0", "+-",
                Fixed(HalfWidth({10, 20, 30}, 4.302653), 1), "0.300", "+-",
                Fixed(HalfWidth({0.2, 0.3, 0.4}, 4.302653), 3)}));
  EXPECT_EQ(Words(rows[2]), (std::vector<std::string>{
                                "b", "0.1", "1/2", "0.900", "5.0", "0.800"}));
  EXPECT_EQ(Words(rows[3]),
            (std::vector<std::string>{"b", "0.2", "0/2", "-", "-", "-"}));
  // aligned: the rows with intervals end where the header does, and their
  // "+-" stand one above the other
  EXPECT_EQ(rows[0].size(), header.size()) << rows[0];
  EXPECT_EQ(rows[1].size(), header.size()) << rows[1];
  const size_t sign = rows[0].find("+-");
  EXPECT_EQ(rows[1].find("+-"), sign);
}

TEST_F(RunSummaryTest, WithoutVariantsOrProbeTheAgentNamesTheRows) {
  std::ofstream(dir_ / "trials.csv")
      << "trial,variant,seed,env,agent,path\n"
         "seed_0,,0,circular_mwm,random,seed_0/episodes.csv\n"
         "seed_1,,1,circular_mwm,random,seed_1/episodes.csv\n";
  for (int seed = 0; seed < 2; ++seed) {
    const fs::path d = dir_ / ("seed_" + std::to_string(seed));
    fs::create_directories(d);
    run_folder::TrialStatus status;
    status.state = run_folder::TrialStatus::State::kComplete;
    run_folder::WriteTrialStatus(d, status);
    std::ofstream(d / "resolved.toml")
        << "[experiment]\nname = \"x\"\n";  // one phase, "main"
    std::ofstream e(d / "episodes.csv");
    e << "episode,phase,steps,return,success,latency\n";
    // 120 episodes: the last 100 count; success in the last 100: 25 or 75
    for (int i = 0; i < 120; ++i) {
      const bool success = i >= 20 && (i - 20) < (seed == 0 ? 25 : 75);
      e << i << ",main,1,0," << (success ? 1 : 0) << ","
        << (i < 20 ? 500 : 10 + seed) << "\n";
    }
  }
  const RunSummary s = SummarizeRun(dir_);
  EXPECT_EQ(s.label_columns, (std::vector<std::string>{"agent"}));
  ASSERT_EQ(s.groups.size(), 1u);
  EXPECT_NEAR(s.groups[0].success.mean, 0.5, 1e-12);
  EXPECT_NEAR(s.groups[0].success.half_width,
              HalfWidth({0.25, 0.75}, 12.706205), 1e-6);
  EXPECT_NEAR(s.groups[0].latency.mean, 10.5, 1e-12);
  EXPECT_TRUE(s.probe_phases.empty());
  const std::string text = FormatRunSummary(s);
  EXPECT_THAT(text, HasSubstr("summary: 2 of 2 trial(s) complete\n"));
  EXPECT_THAT(text, HasSubstr("phase \"main\""));
  EXPECT_THAT(text, Not(HasSubstr("target quadrant")));
  EXPECT_THAT(text, Not(HasSubstr("missing")));
  EXPECT_THAT(text, HasSubstr("random"));
}

// Two sweep keys name a platform: which is the unit is not known, so
// neither is pooled (navlab report asks for --platform-key).
TEST_F(RunSummaryTest, SeveralPlatformKeysPoolNone) {
  std::ofstream index(dir_ / "trials.csv");
  index << "trial,variant,env.platform_seed,env.platform_radius,seed,env,agent,"
           "path\n";
  for (const char* seed : {"1", "2"}) {
    for (const char* radius : {"0.5", "0.75"}) {
      const std::string id = std::string("s") + seed + "r" + radius;
      index << id << ",," << seed << "," << radius << ",0,circular_mwm,random,"
            << id << "/episodes.csv\n";
    }
  }
  index.close();
  const RunSummary s = SummarizeRun(dir_);
  EXPECT_EQ(s.platform_key, "");
  EXPECT_EQ(
      s.platform_candidates,
      (std::vector<std::string>{"env.platform_seed", "env.platform_radius"}));
  EXPECT_EQ(s.label_columns,
            (std::vector<std::string>{"agent", "env.platform_seed",
                                      "env.platform_radius"}));
  EXPECT_EQ(s.groups.size(), 4u);
  EXPECT_EQ(s.not_started, 4);
  EXPECT_THAT(
      FormatRunSummary(s),
      AllOf(HasSubstr("0 of 4 trial(s) complete, 4 missing (4 not started)"),
            Not(HasSubstr("pooled"))));
}

TEST_F(RunSummaryTest, AFolderWithoutTrialsCsvIsAnError) {
  EXPECT_THROW(SummarizeRun(dir_), Error);
}

}  // namespace
}  // namespace navlab
