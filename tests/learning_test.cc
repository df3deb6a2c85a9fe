// A small deterministic learning test for every learning agent: in a small
// pool with a large platform, 300 training episodes must bring each agent
// far below the random agent's escape latency. It fails when learning
// breaks (a wrong gradient, a broken target, replay or optimiser) and runs
// in a few seconds. Also: a training run is bit-for-bit reproducible.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "cli.h"
#include "testing/cli_testing.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using test_support::ReadFile;

struct Summary {
  int episodes = 0;
  double mean_steps = 0.0;       // over all episodes
  double last_mean_steps = 0.0;  // over the last 50
  double last_success = 0.0;     // over the last 50
  double best_block_steps = 1e9;  // the best of the 50-episode blocks
};

// The fields of one CSV line (no quoted fields in these files).
std::vector<std::string> Fields(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream s(line);
  std::string field;
  while (std::getline(s, field, ',')) out.push_back(field);
  return out;
}

// episodes.csv, read by column name: steps and success of every episode.
Summary Summarise(const fs::path& csv) {
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  const std::vector<std::string> header = Fields(line);
  const auto column = [&header](const char* name) {
    const auto it = std::find(header.begin(), header.end(), name);
    EXPECT_NE(it, header.end()) << name;
    return static_cast<size_t>(it - header.begin());
  };
  const size_t steps = column("steps"), success = column("success");
  std::vector<std::pair<int, int>> rows;
  while (std::getline(in, line)) {
    const std::vector<std::string> f = Fields(line);
    rows.emplace_back(std::stoi(f.at(steps)), std::stoi(f.at(success)));
  }
  Summary out;
  out.episodes = static_cast<int>(rows.size());
  const size_t last = rows.size() > 50 ? rows.size() - 50 : 0;
  int n_last = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    out.mean_steps += rows[i].first;
    if (i >= last) {
      out.last_mean_steps += rows[i].first;
      out.last_success += rows[i].second;
      ++n_last;
    }
  }
  for (size_t b = 0; b + 50 <= rows.size(); b += 50) {
    double sum = 0.0;
    for (size_t i = b; i < b + 50; ++i) sum += rows[i].first;
    out.best_block_steps = std::min(out.best_block_steps, sum / 50.0);
  }
  out.mean_steps /= static_cast<double>(std::max<size_t>(1, rows.size()));
  out.last_mean_steps /= std::max(1, n_last);
  out.last_success /= std::max(1, n_last);
  return out;
}

// Each agent's episodes.csv of the run in `part` is a prefix of its
// episodes.csv in `full` (a shorter run of the same trial).
void ExpectPrefix(const fs::path& full, const fs::path& part,
                  std::initializer_list<const char*> agents, const std::string& seed) {
  for (const char* agent : agents) {
    SCOPED_TRACE(agent);
    const std::string whole = ReadFile(full / agent / seed / "episodes.csv");
    const std::string prefix = ReadFile(part / agent / seed / "episodes.csv");
    ASSERT_GT(prefix.size(), 100u);
    EXPECT_EQ(whole.substr(0, prefix.size()), prefix);
  }
}

class LearningTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // ctest runs each test in its own process, possibly at the same time
    dir_ = fs::temp_directory_path() /
           ("navlab_learning_test_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    std::ostringstream out, err;
    code_ = RunCli({"run", std::string(NAVLAB_TEST_DATA_DIR) + "/learning/small_maze.toml",
                    "--out", (dir_ / "a").string(), "--jobs", "2", "--quiet"},
                   out, err);
    error_ = err.str();
    if (code_ == 0) {
      std::ostringstream out2, err2;
      code_ = RunCli({"run",
                      std::string(NAVLAB_TEST_DATA_DIR) + "/learning/framestack_seeds.toml",
                      "--out", (dir_ / "f").string(), "--jobs", "2", "--quiet"},
                     out2, err2);
      error_ = err2.str();
    }
    if (code_ == 0) {
      std::ostringstream out3, err3;
      code_ = RunCli({"run", std::string(NAVLAB_TEST_DATA_DIR) + "/learning/bf16_seeds.toml",
                      "--out", (dir_ / "h").string(), "--jobs", "2", "--quiet"},
                     out3, err3);
      error_ = err3.str();
    }
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }

  static inline fs::path dir_;
  static inline int code_ = -1;
  static inline std::string error_;
};

TEST_F(LearningTest, EveryLearnerBeatsTheRandomAgentByAWideMargin) {
  ASSERT_EQ(code_, 0) << error_;
  const Summary random = Summarise(dir_ / "a" / "random" / "seed_0" / "episodes.csv");
  ASSERT_EQ(random.episodes, 300);
  // the random agent needs ~50 steps; a learner that found the platform
  // needs ~10
  EXPECT_GT(random.mean_steps, 40.0);
  for (const char* agent : {"dtqn", "drqn"}) {
    const Summary s = Summarise(dir_ / "a" / agent / "seed_0" / "episodes.csv");
    SCOPED_TRACE(agent);
    ASSERT_EQ(s.episodes, 300);
    EXPECT_LT(s.last_mean_steps, 0.4 * random.mean_steps);
    EXPECT_GE(s.last_success, 0.9);
  }
  // The memory-less control learns (~20-30 steps at its best) and then falls
  // into loops as epsilon reaches its floor, as a reactive policy in a
  // partially observable maze does; averaged over three seeds, its best
  // 50-episode stretch must beat random by a wide margin.
  double best = 0.0;
  for (int seed = 0; seed < 3; ++seed) {
    const Summary f = Summarise(dir_ / "f" / "framestack_dqn" /
                                ("seed_" + std::to_string(seed)) / "episodes.csv");
    ASSERT_EQ(f.episodes, 300);
    best += f.best_block_steps / 3.0;
  }
  EXPECT_LT(best, 0.7 * random.mean_steps);
}

// The experimental bf16 products (agent.precision): both learners still
// learn, on average over three seeds, and take another course than fp32.
TEST_F(LearningTest, LearnersWithBf16ProductsLearn) {
  ASSERT_EQ(code_, 0) << error_;
  const Summary random = Summarise(dir_ / "a" / "random" / "seed_0" / "episodes.csv");
  for (const char* agent : {"dtqn", "drqn"}) {
    const std::string name = std::string(agent) + "_bf16";
    SCOPED_TRACE(name);
    double best = 0.0;
    for (int seed = 0; seed < 3; ++seed) {
      const fs::path seed_dir = dir_ / "h" / name / ("seed_" + std::to_string(seed));
      const Summary s = Summarise(seed_dir / "episodes.csv");
      ASSERT_EQ(s.episodes, 300);
      best += s.best_block_steps / 3.0;
    }
    // fp32 and bf16 alike reach ~7-15 steps; random needs ~50
    EXPECT_LT(best, 0.5 * random.mean_steps);
    EXPECT_NE(ReadFile(dir_ / "a" / agent / "seed_0" / "episodes.csv"),
              ReadFile(dir_ / "h" / name / "seed_0" / "episodes.csv"));
  }
}

TEST_F(LearningTest, TrainingIsReproducibleBitForBit) {
  ASSERT_EQ(code_, 0) << error_;
  std::ostringstream out, err;
  ASSERT_EQ(RunCli({"run", std::string(NAVLAB_TEST_DATA_DIR) + "/learning/small_maze.toml",
                    "--out", (dir_ / "b").string(), "--jobs", "1", "--quiet",
                    "--set", "experiment.episodes=60"},
                   out, err),
            0)
      << err.str();
  // a shorter run is a prefix of the longer one, with 1 job instead of 2
  ExpectPrefix(dir_ / "a", dir_ / "b", {"dtqn", "drqn"}, "seed_0");
  std::ostringstream out2, err2;
  ASSERT_EQ(RunCli({"run", std::string(NAVLAB_TEST_DATA_DIR) + "/learning/small_maze.toml",
                    "--out", (dir_ / "c").string(), "--jobs", "2", "--quiet",
                    "--set", "experiment.episodes=60"},
                   out2, err2),
            0)
      << err2.str();
  for (const char* agent : {"dtqn", "drqn"}) {
    SCOPED_TRACE(agent);
    EXPECT_EQ(ReadFile(dir_ / "b" / agent / "seed_0" / "model.safetensors"),
              ReadFile(dir_ / "c" / agent / "seed_0" / "model.safetensors"));
    EXPECT_EQ(ReadFile(dir_ / "b" / agent / "seed_0" / "episodes.csv"),
              ReadFile(dir_ / "c" / agent / "seed_0" / "episodes.csv"));
  }
  // bf16 too: a shorter run with 1 job is a prefix of the 2-job run
  std::ostringstream out3, err3;
  ASSERT_EQ(RunCli({"run", std::string(NAVLAB_TEST_DATA_DIR) + "/learning/bf16_seeds.toml",
                    "--out", (dir_ / "i").string(), "--jobs", "1", "--quiet",
                    "--set", "experiment.episodes=60", "--set", "experiment.seeds=[1]"},
                   out3, err3),
            0)
      << err3.str();
  ExpectPrefix(dir_ / "h", dir_ / "i", {"dtqn_bf16", "drqn_bf16"}, "seed_1");
}

}  // namespace
}  // namespace navlab
