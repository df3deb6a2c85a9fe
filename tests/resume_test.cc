// Interrupted runs: the `navlab` binary killed (SIGKILL) at random points and
// resumed gives the same bytes as a run that was never interrupted; SIGTERM
// saves and exits 75; an output folder is locked while a run writes into it;
// shards of one experiment fill one folder as one run would; --overwrite
// deletes only what navlab wrote. The runs are real processes (spawned), so
// that a kill is a kill.
#include <gmock/gmock.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "navlab/random.h"
#include "testing/cli_testing.h"

extern char** environ;

namespace navlab {
namespace {

namespace fs = std::filesystem;
using test_support::ReadFile;
using ::testing::AllOf;
using ::testing::HasSubstr;

const fs::path kNavlab = fs::path(NAVLAB_BINARY_DIR) / "bin" / "navlab";

// A started `navlab` process, its stdout and stderr going to files.
class Process {
 public:
  Process(const std::vector<std::string>& args, const fs::path& log) {
    std::vector<std::string> all = {kNavlab.string()};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log.c_str(),
                                     O_WRONLY | O_CREAT | O_APPEND, 0644);
    posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
    const int rc = posix_spawn(&pid_, kNavlab.c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    if (rc != 0) pid_ = -1;
  }
  ~Process() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      Wait();
    }
  }
  bool started() const { return pid_ > 0; }
  void Signal(int signal) const { kill(pid_, signal); }
  // The exit code, or 128 + the signal that ended it.
  int Wait() {
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }

 private:
  pid_t pid_ = -1;
};

// Runs navlab to the end; returns its exit code.
int RunToEnd(const std::vector<std::string>& args, const fs::path& log) {
  Process p(args, log);
  if (!p.started()) return -1;
  return p.Wait();
}

// Every file under `dir`, relative, with its bytes, but navlab's own
// bookkeeping (.navlab/: the marker and the lock; the trials' lock files).
std::map<std::string, std::string> Snapshot(const fs::path& dir) {
  std::map<std::string, std::string> out;
  for (auto it = fs::recursive_directory_iterator(dir); it != fs::recursive_directory_iterator();
       ++it) {
    const std::string name = it->path().filename().string();
    if (it->is_directory() && name == ".navlab") {
      it.disable_recursion_pending();
      continue;
    }
    if (!it->is_regular_file() || name == ".lock") continue;
    out[it->path().lexically_relative(dir).generic_string()] = ReadFile(it->path());
  }
  return out;
}

class ResumeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("navlab_resume_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }

  fs::path Write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    std::ofstream(p) << text;
    return p;
  }

  // A random-agent experiment of two trials that takes a few seconds, with
  // trajectories and checkpoints (every output kind a trial writes).
  fs::path RandomExperiment(int episodes = 2000) {
    return Write("random.toml", fmt_random(episodes));
  }
  static std::string fmt_random(int episodes) {
    return "[experiment]\nname = \"r\"\nseeds = [0, 1]\nepisodes = " + std::to_string(episodes) +
           "\ntrajectory_every = 7\ncheckpoint_every = 500\n"
           "[env]\nplugin = \"circular_mwm\"\n[agent]\nplugin = \"random\"\n";
  }

  // Kills a run of `file` into `out` `kills` times at random moments, each
  // time resuming, then lets it finish; checks the folder against `reference`.
  void KillAndResume(const fs::path& file, const fs::path& out, const std::string& first_trial,
                     const std::map<std::string, std::string>& reference, int kills,
                     int max_delay_ms, uint64_t seed) {
    Rng rng(seed);
    const fs::path log = dir_ / "log.txt";
    int killed_running = 0;
    int saved_at_max = 0;  // the furthest saved state seen after a kill
    for (int i = 0; i < kills; ++i) {
      Process p({"run", file.string(), "--out", out.string(), "--resume", "--quiet",
                 "--state-every", "3ep"},
                log);
      ASSERT_TRUE(p.started());
      const int delay = 20 + static_cast<int>(rng.UniformInt(static_cast<uint64_t>(max_delay_ms)));
      std::this_thread::sleep_for(std::chrono::milliseconds(delay));
      p.Signal(SIGKILL);
      if (p.Wait() == 128 + SIGKILL) ++killed_running;
      const std::string status = ReadFile(out / first_trial / "status.toml");
      const auto at = status.find("episodes_done = ");
      if (at != std::string::npos) {
        saved_at_max = std::max(saved_at_max, std::stoi(status.substr(at + 16)));
      }
    }
    // Most kills must hit a running process, and some run must have resumed
    // from a saved state, or the test tests nothing.
    EXPECT_GE(killed_running, kills / 2) << ReadFile(log);
    EXPECT_GT(saved_at_max, 0) << "no kill came after a saved state";
    ASSERT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--resume", "--quiet"}, log), 0)
        << ReadFile(log);
    const auto resumed = Snapshot(out);
    ASSERT_EQ(resumed.size(), reference.size()) << ReadFile(log);
    for (const auto& [name, bytes] : reference) {
      ASSERT_TRUE(resumed.count(name)) << name << " missing after resume";
      EXPECT_TRUE(resumed.at(name) == bytes) << name << " differs after resume";
    }
  }

  fs::path dir_;
};

TEST_F(ResumeTest, KilledRandomRunsResumeToTheSameBytes) {
  const fs::path file = RandomExperiment();
  const fs::path ref = dir_ / "ref";
  ASSERT_EQ(RunToEnd({"run", file.string(), "--out", ref.string(), "--quiet"}, dir_ / "log.txt"), 0);
  const auto reference = Snapshot(ref);
  ASSERT_TRUE(reference.count("seed_0/episodes.csv"));
  ASSERT_TRUE(reference.count("seed_0/trajectories.csv"));
  ASSERT_TRUE(reference.count("seed_0/status.toml"));
  KillAndResume(file, dir_ / "killed", "seed_0", reference, 6, 1500, 1);
}

TEST_F(ResumeTest, KilledDtqnRunsWithReplayAndDropoutResumeToTheSameBytes) {
  // The tiny preset learns from the first episodes: replay, updates, target
  // copies, epsilon schedule and dropout masks all run across the kills.
  const fs::path file = Write(
      "dtqn.toml",
      "[experiment]\nname = \"d\"\nseeds = [3]\nepisodes = 150\ntrajectory_every = 11\n"
      "checkpoint_every = 50\n[env]\nplugin = \"circular_mwm\"\nradius = 5.0\n"
      "platform_max_distance = 2.5\nplatform_radius = 0.75\nmax_steps = 60\n"
      "[[encoder]]\nplugin = \"sightlines_normalized\"\n"
      "[agent]\nplugin = \"dtqn\"\npreset = \"tiny\"\ndropout = 0.1\n");
  const fs::path ref = dir_ / "ref";
  const auto started = std::chrono::steady_clock::now();
  ASSERT_EQ(RunToEnd({"run", file.string(), "--out", ref.string(), "--quiet"}, dir_ / "log.txt"), 0)
      << ReadFile(dir_ / "log.txt");
  const auto took = std::chrono::duration_cast<std::chrono::milliseconds>(
                        std::chrono::steady_clock::now() - started)
                        .count();
  const auto reference = Snapshot(ref);
  ASSERT_TRUE(reference.count("seed_3/model.safetensors"));
  ASSERT_TRUE(reference.count("seed_3/checkpoints/episode_000050/model.safetensors"));
  KillAndResume(file, dir_ / "killed", "seed_3", reference, 5, static_cast<int>(std::max<int64_t>(took, 200)),
                2);
}

TEST_F(ResumeTest, SigtermSavesTheStateAndExitsResumable) {
  const fs::path file = RandomExperiment(4000);
  const fs::path ref = dir_ / "ref", out = dir_ / "out", log = dir_ / "log.txt";
  ASSERT_EQ(RunToEnd({"run", file.string(), "--out", ref.string(), "--quiet"}, log), 0);
  {
    Process p({"run", file.string(), "--out", out.string(), "--quiet"}, log);
    // once the trials run (a fixed wait can outlast a run on a fast machine)
    for (int i = 0; i < 1000 && !fs::exists(out / "seed_0" / "status.toml"); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    p.Signal(SIGTERM);
    ASSERT_EQ(p.Wait(), 75) << ReadFile(log);
  }
  EXPECT_THAT(ReadFile(log), HasSubstr("--resume"));
  // A stopped trial has no episodes.csv (readers cannot take it for a
  // finished one) and a status that says where it is.
  EXPECT_FALSE(fs::exists(out / "seed_0" / "episodes.csv"));
  EXPECT_THAT(ReadFile(out / "seed_0" / "status.toml"), HasSubstr("state = \"partial\""));
  EXPECT_TRUE(fs::exists(out / "seed_0" / "state.navlab"));
  const std::string status = ReadFile(out / "seed_0" / "status.toml");
  const size_t at = status.find("episodes_done = ");
  ASSERT_NE(at, std::string::npos) << status;
  const int saved = std::stoi(status.substr(at + 16));
  ASSERT_GE(saved, 1);  // it stops at an episode's end
  ASSERT_EQ(RunToEnd({"status", out.string()}, log), 3);
  // not --quiet: off a terminal, a line per trial, which says where it resumed
  ASSERT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--resume"}, log), 0);
  EXPECT_THAT(ReadFile(log), HasSubstr("trial seed_0: complete, 4000 episodes in "));
  EXPECT_THAT(ReadFile(log),
              HasSubstr(" s (resumed at episode " + std::to_string(saved) + "; "));
  EXPECT_TRUE(Snapshot(out) == Snapshot(ref));
  EXPECT_FALSE(fs::exists(out / "seed_0" / "state.navlab"));
  ASSERT_EQ(RunToEnd({"status", out.string()}, log), 0);
}

TEST_F(ResumeTest, SigtermWhileThePapersNetworkTrainsSavesTheState) {
  // The paper's network (L = 5) on one thread spends most of its time in
  // oneDNN's JIT GEMM kernels, where a signal handler, run on the
  // interrupted stack, once wrote its frame over the heap and the state
  // save aborted. Signals are now taken by a thread of their own.
  const fs::path file = fs::path(NAVLAB_SOURCE_DIR) / "experiments" / "paper" / "L5.toml";
  for (int round = 0; round < 2; ++round) {
    const fs::path out = dir_ / ("out" + std::to_string(round)), log = dir_ / "log.txt";
    const fs::path trial = out / "agent.context_length=5" / "seed_0";
    Process p({"run", file.string(), "--out", out.string(), "--set", "experiment.seeds=[0]",
               "--jobs", "1", "--threads", "1", "--state-every", "1ep", "--quiet",
               "--no-report"},
              log);
    ASSERT_TRUE(p.started());
    // past the replay's pre-fill (1,000 steps): training
    const int past = 3 + round;
    bool training = false;
    for (int i = 0; i < 3000 && !training; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      const std::string status = ReadFile(trial / "status.toml");
      const size_t at = status.find("episodes_done = ");
      training = at != std::string::npos &&
                 std::stoi(status.substr(at + std::string("episodes_done = ").size())) >= past;
    }
    ASSERT_TRUE(training) << ReadFile(log);
    std::this_thread::sleep_for(std::chrono::milliseconds(100 + 150 * round));
    p.Signal(SIGTERM);
    ASSERT_EQ(p.Wait(), 75) << ReadFile(log);
    EXPECT_TRUE(fs::exists(trial / "state.navlab"));
    EXPECT_THAT(ReadFile(trial / "status.toml"), HasSubstr("state = \"partial\""));
  }
}

TEST_F(ResumeTest, ASecondRunIntoALockedFolderIsRefused) {
  // long enough that the first run still holds the folder while three other
  // navlab processes try it, on a fast machine too
  const fs::path file = RandomExperiment(20000);
  const fs::path out = dir_ / "out", log = dir_ / "log.txt", log2 = dir_ / "log2.txt";
  Process first({"run", file.string(), "--out", out.string(), "--quiet"}, log);
  // wait until the first run holds the folder
  for (int i = 0; i < 200 && !fs::exists(out / "seed_0" / "status.toml"); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--resume", "--quiet"}, log2), 2);
  EXPECT_THAT(ReadFile(log2), HasSubstr("in use by another navlab run"));
  EXPECT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--overwrite", "--quiet"}, log2), 2);
  EXPECT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--shard", "1/2",
                      "--resume", "--quiet"},
                     log2),
            2);
  EXPECT_EQ(first.Wait(), 0) << ReadFile(log);
  // the first run's results are whole
  EXPECT_THAT(ReadFile(out / "seed_1" / "status.toml"), HasSubstr("state = \"complete\""));
  // once it is done the folder is free (the kernel dropped the lock)
  EXPECT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--resume", "--quiet"}, log2), 0);
}

TEST_F(ResumeTest, ConcurrentShardsFillOneFolderAsOneRunWould) {
  const fs::path file = Write(
      "shards.toml",
      "[experiment]\nname = \"s\"\nseeds = [0, 1, 2, 3, 4]\nepisodes = 300\n"
      "trajectory_every = 50\n[env]\nplugin = \"circular_mwm\"\n"
      "[[variant]]\nname = \"a\"\nagent.plugin = \"random\"\n"
      "[[variant]]\nname = \"b\"\nagent.plugin = \"oracle\"\n");
  const fs::path ref = dir_ / "ref", out = dir_ / "out", log = dir_ / "log.txt";
  ASSERT_EQ(RunToEnd({"run", file.string(), "--out", ref.string(), "--quiet"}, log), 0);
  {
    std::vector<std::unique_ptr<Process>> shards;
    for (int k = 1; k <= 3; ++k) {
      shards.push_back(std::make_unique<Process>(
          std::vector<std::string>{"run", file.string(), "--out", out.string(), "--shard",
                                   std::to_string(k) + "/3", "--resume", "--quiet"},
          log));
    }
    for (auto& s : shards) EXPECT_EQ(s->Wait(), 0) << ReadFile(log);
  }
  EXPECT_TRUE(Snapshot(out) == Snapshot(ref));
  EXPECT_EQ(RunToEnd({"status", out.string()}, log), 0);
}

TEST_F(ResumeTest, ResumeRefusesAFolderOfAnotherExperiment) {
  const fs::path out = dir_ / "out", log = dir_ / "log.txt";
  ASSERT_EQ(RunToEnd({"run", RandomExperiment(20).string(), "--out", out.string(), "--quiet"}, log),
            0);
  const fs::path other = Write("other.toml", fmt_random(30));
  EXPECT_EQ(RunToEnd({"run", other.string(), "--out", out.string(), "--resume", "--quiet"}, log), 2);
  EXPECT_THAT(ReadFile(log), HasSubstr("another experiment"));
  // --set makes another experiment too
  EXPECT_EQ(RunToEnd({"run", RandomExperiment(20).string(), "--set", "env.max_steps=50", "--out",
                      out.string(), "--resume", "--quiet"},
                     log),
            2);
}

TEST_F(ResumeTest, OverwriteDeletesOnlyWhatNavlabWrote) {
  const fs::path file = RandomExperiment(20);
  const fs::path log = dir_ / "log.txt";
  // The issue's case: the experiment file inside --out, and the user's notes.
  const fs::path proj = dir_ / "proj";
  fs::create_directories(proj / "data");
  std::ofstream(proj / "notes.txt") << "mine";
  std::ofstream(proj / "data" / "keep.csv") << "a,b\n";
  fs::copy_file(file, proj / "experiment.toml");
  EXPECT_EQ(RunToEnd({"run", (proj / "experiment.toml").string(), "--out", proj.string(),
                      "--overwrite", "--quiet"},
                     log),
            2);
  EXPECT_EQ(ReadFile(proj / "notes.txt"), "mine");
  EXPECT_EQ(ReadFile(proj / "data" / "keep.csv"), "a,b\n");
  EXPECT_TRUE(fs::exists(proj / "experiment.toml"));

  // A navlab folder with one file added by hand inside a trial: refused,
  // nothing deleted.
  const fs::path out = dir_ / "out";
  ASSERT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--quiet"}, log), 0);
  std::ofstream(out / "seed_1" / "analysis.ipynb") << "{}";
  EXPECT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--overwrite", "--quiet"}, log),
            2);
  EXPECT_THAT(ReadFile(log), HasSubstr("seed_1/analysis.ipynb"));
  EXPECT_TRUE(fs::exists(out / "seed_0" / "episodes.csv"));
  fs::remove(out / "seed_1" / "analysis.ipynb");
  EXPECT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--overwrite", "--quiet"}, log),
            0)
      << ReadFile(log);

  // What navlab eval and export wrote into the folder is navlab's too:
  // an eval folder's attention.csv and hidden.csv, an export's listed files.
  ASSERT_EQ(RunToEnd({"eval", (out / "seed_0").string(), "--episodes", "1"}, log), 0)
      << ReadFile(log);
  std::ofstream(out / "seed_0" / "eval" / "attention.csv") << "episode\n";
  std::ofstream(out / "seed_0" / "eval" / "hidden.csv") << "episode\n";
  ASSERT_EQ(RunToEnd({"export", out.string(), "--format", "rtrack"}, log), 0) << ReadFile(log);
  ASSERT_TRUE(fs::exists(out / "export_rtrack" / "experiment.csv"));
  std::ofstream(out / "export_rtrack" / "tracks" / "my_analysis.R") << "x";
  EXPECT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--overwrite", "--quiet"}, log),
            2);
  EXPECT_THAT(ReadFile(log), AllOf(HasSubstr("1 file(s) navlab did not write"),
                                   HasSubstr("export_rtrack/tracks/my_analysis.R")));
  // export --overwrite keeps it too
  EXPECT_EQ(RunToEnd({"export", out.string(), "--format", "rtrack", "--overwrite"}, log), 2);
  EXPECT_EQ(ReadFile(out / "export_rtrack" / "tracks" / "my_analysis.R"), "x");
  fs::remove(out / "export_rtrack" / "tracks" / "my_analysis.R");
  ASSERT_EQ(RunToEnd({"export", out.string(), "--format", "rtrack", "--overwrite"}, log), 0)
      << ReadFile(log);
  EXPECT_EQ(RunToEnd({"run", file.string(), "--out", out.string(), "--overwrite", "--quiet"}, log),
            0)
      << ReadFile(log);
  EXPECT_FALSE(fs::exists(out / "seed_0" / "eval"));
  EXPECT_FALSE(fs::exists(out / "export_rtrack"));
}

}  // namespace
}  // namespace navlab
